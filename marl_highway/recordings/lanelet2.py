"""Lanelet2 maps (OSM XML) of the levelX recordings, read as far as putting exiD's tracks on
the world's straight road needs.

A map is nodes (WGS84 ``lat`` / ``lon``), ways (lists of node references) and relations of
``type=lanelet`` with a ``left`` and a ``right`` way member: a lanelet is the lane between
its two boundaries, driven in the direction in which the left one lies on its left (the
ways themselves may point either way; Lanelet2 aligns them so). Two lanelets are neighbours
(side by side, in the same direction) when one's right boundary is the other's left one
(the same way, as Lanelet2 requires for a lane change between them); a lanelet succeeds
another when both its boundaries start where the other's end.

A recording's local frame is the UTM projection of the map (WGS84 ellipsoid; the zone, of the
nodes' longitude and its two neighbours, in which the map lies nearest the recording's
origin) less the recording's ``xUtmOrigin`` / ``yUtmOrigin``; the projection is pyproj's (the
``recordings`` extra). ``road_frame`` turns one carriageway into the world's straight road:
its ``x`` is the arc length along the carriageway's left edge, its ``y`` the distance to the
right of that edge counted up from the right edge of the rightmost lane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple
from xml.etree import ElementTree

import numpy as np

from marl_highway.recordings.errors import RecordingError

JOINT_TOLERANCE = 0.1
"""m: a lanelet succeeds another when each of its boundaries starts within this of where
the other's ends (exact where the lanelets share the nodes, as levelX's maps do)."""
VEHICLE_SUBTYPES = ("road", "highway", "play_street", "emergency_lane", "bus_lane")
"""Lanelet2's lanelet subtypes that vehicles drive on (a lanelet without a subtype is a
road); a crosswalk's, walkway's, bicycle lane's or rail's lanelets are not read."""
CURVATURE_WINDOW = 20.0
"""m of arc over which a reference line's curvature is taken (``curvature``)."""
PROJECTION_CHUNK = 4096
"""Points projected onto the reference line at once (bounds the ``(points, segments)``
arrays to a few tens of MB)."""


@dataclass(frozen=True, eq=False)
class Lanelet:
    """One lanelet: its ``left`` ``(N, 2)`` and ``right`` ``(M, 2)`` boundaries (m, in the
    recording's local frame, both along its direction of travel, ``_aligned``) and the ids
    of their ways."""

    id: int
    left_way: int
    right_way: int
    left: np.ndarray
    right: np.ndarray


@dataclass(frozen=True, eq=False)
class LaneletMap:
    """The lanelets of one map file (``path``) and their topology: ``left_of`` /
    ``right_of`` the neighbour on that side (absent: none), ``successors`` /
    ``predecessors`` the lanelets that continue it forwards / backwards."""

    path: Path
    lanelets: dict[int, Lanelet]
    left_of: dict[int, int]
    right_of: dict[int, int]
    successors: dict[int, tuple[int, ...]]
    predecessors: dict[int, tuple[int, ...]]

    def leftmost(self, lanelet: int) -> int:
        """The leftmost lanelet of ``lanelet``'s cross-section (its neighbours on the left,
        followed to the last)."""
        seen = {lanelet}
        while lanelet in self.left_of and self.left_of[lanelet] not in seen:
            lanelet = self.left_of[lanelet]
            seen.add(lanelet)
        return lanelet

    def cross_section(self, lanelet: int) -> list[int]:
        """``lanelet`` and its neighbours on the right, from left to right."""
        lanes = [lanelet]
        while lanes[-1] in self.right_of and self.right_of[lanes[-1]] not in lanes:
            lanes.append(self.right_of[lanes[-1]])
        return lanes


def utm_coordinates(
    latitude: np.ndarray, longitude: np.ndarray, origin: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """``(easting, northing)`` m of WGS84 ``latitude`` / ``longitude`` (degrees, same shape)
    in the UTM zone, of their mean longitude's and its two neighbours, in which their mean
    lies nearest ``origin`` (the recording's ``xUtmOrigin``, ``yUtmOrigin``, m).

    Raises:
        ImportError: pyproj is not installed (the ``recordings`` extra).
    """
    try:
        from pyproj import Transformer
    except ImportError:
        raise ImportError(
            "an exiD recording's map is in WGS84 and is projected to UTM with pyproj, which "
            "is not installed: pip install 'marl-highway[recordings]'"
        ) from None
    hemisphere = 32600 if float(np.mean(latitude)) >= 0.0 else 32700
    zone = int((float(np.mean(longitude)) + 180.0) // 6.0) + 1
    best = None
    for candidate in (zone, zone - 1, zone + 1):
        if not 1 <= candidate <= 60:
            continue
        transformer = Transformer.from_crs("EPSG:4326", f"EPSG:{hemisphere + candidate}",
                                           always_xy=True)  # fmt: skip
        easting, northing = transformer.transform(longitude, latitude)
        miss = math.hypot(np.mean(easting) - origin[0], np.mean(northing) - origin[1])
        if best is None or miss < best[0]:
            best = (miss, np.asarray(easting, np.float64), np.asarray(northing, np.float64))
    return best[1], best[2]


def _integer(path: Path, element: ElementTree.Element, key: str) -> int:
    text = element.get(key)
    try:
        return int(text)
    except (TypeError, ValueError):
        problem = f"{element.tag} {element.get('id')!r}: {key} {text!r} is not an integer"
        raise RecordingError(path, None, None, problem) from None


def _nodes(
    path: Path, root: ElementTree.Element, origin: tuple[float, float]
) -> tuple[np.ndarray, dict[int, int]]:
    """``(K, 2)`` local positions (m) of the map's nodes and each node id's row (OSM numbers
    each kind of element on its own: a node and a way may share an id)."""
    node_ids, latitude, longitude = [], [], []
    for node in root.iter("node"):
        node_ids.append(_integer(path, node, "id"))
        try:
            latitude.append(float(node.get("lat")))
            longitude.append(float(node.get("lon")))
        except (TypeError, ValueError):
            problem = f"node {node.get('id')!r}: lat / lon {node.get('lat')!r}, "
            problem += f"{node.get('lon')!r} are not numbers"
            raise RecordingError(path, None, None, problem) from None
    if not node_ids:
        raise RecordingError(path, None, None, "no nodes")
    easting, northing = utm_coordinates(np.array(latitude), np.array(longitude), origin)
    local = np.stack([easting - origin[0], northing - origin[1]], axis=-1)
    return local, {node: row for row, node in enumerate(node_ids)}


def read_lanelet_map(path: str | Path, origin: tuple[float, float]) -> LaneletMap:
    """The lanelets of the Lanelet2 map ``path`` in the local frame of a recording whose UTM
    origin is ``origin`` (m; module docstring).

    Raises:
        RecordingError: the file is missing or not OSM XML, or an element of it is malformed
            (a node without a numeric position, a lanelet without a left or right way, a
            reference to an element the file does not have), named in the message.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(path, None, None, "no such file")
    try:
        root = ElementTree.parse(path).getroot()
    except ElementTree.ParseError as error:
        raise RecordingError(path, None, None, f"not OSM XML ({error})") from None
    local, row_of = _nodes(path, root, origin)
    ways = {
        _integer(path, way, "id"): [_integer(path, nd, "ref") for nd in way.iter("nd")]
        for way in root.iter("way")
    }

    def points(lanelet: int, way: int) -> np.ndarray:
        if way not in ways:
            raise RecordingError(path, None, None, f"lanelet {lanelet}: no way {way}")
        missing = [node for node in ways[way] if node not in row_of]
        if missing or len(ways[way]) < 2:
            problem = f"way {way} of lanelet {lanelet}: "
            problem += f"no node {missing[0]}" if missing else "fewer than two nodes"
            raise RecordingError(path, None, None, problem)
        return local[[row_of[node] for node in ways[way]]]

    lanelets: dict[int, Lanelet] = {}
    for relation in root.iter("relation"):
        tags = {tag.get("k"): tag.get("v") for tag in relation.iter("tag")}
        if tags.get("type") != "lanelet":
            continue
        identifier = _integer(path, relation, "id")
        members = {
            member.get("role"): _integer(path, member, "ref")
            for member in relation.iter("member")
            if member.get("type") == "way"
        }
        for side in ("left", "right"):
            if side not in members:
                problem = f"lanelet {identifier}: no {side!r} way member"
                raise RecordingError(path, None, None, problem)
        if tags.get("subtype", "road") not in VEHICLE_SUBTYPES:
            continue
        left, right = _aligned(points(identifier, members["left"]),
                               points(identifier, members["right"]))  # fmt: skip
        lanelets[identifier] = Lanelet(identifier, members["left"], members["right"], left, right)
    if not lanelets:
        raise RecordingError(path, None, None, "no lanelet relations")
    return LaneletMap(path, lanelets, *_topology(lanelets))


def _aligned(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``left`` and ``right`` boundaries ``(N, 2)``, ``(M, 2)`` turned, as Lanelet2 aligns a
    lanelet's bounds, to run side by side in the one direction in which the designated left
    one lies on the left: a way of the file may point either way."""
    along = np.linalg.norm(left[0] - right[0]) + np.linalg.norm(left[-1] - right[-1])
    against = np.linalg.norm(left[0] - right[-1]) + np.linalg.norm(left[-1] - right[0])
    if against < along:
        left = left[::-1]
    # the outline along the right bound and back along the left one is counter-clockwise
    # (positive area) exactly when the left bound lies on the left of that direction
    outline = np.concatenate([right, left[::-1]])
    x, y = outline[:, 0], outline[:, 1]
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    return (left[::-1], right[::-1]) if area < 0.0 else (left, right)


def _topology(lanelets: dict[int, Lanelet]):
    """``left_of``, ``right_of``, ``successors``, ``predecessors`` of ``LaneletMap``."""
    by_left_way = {lanelet.left_way: lanelet.id for lanelet in lanelets.values()}
    right_of, left_of = {}, {}
    for lanelet in lanelets.values():
        neighbour = by_left_way.get(lanelet.right_way)
        if neighbour is not None and neighbour != lanelet.id:
            right_of[lanelet.id] = neighbour
            left_of[neighbour] = lanelet.id
    ids = list(lanelets)
    starts = np.array([[lanelets[i].left[0], lanelets[i].right[0]] for i in ids])
    ends = np.array([[lanelets[i].left[-1], lanelets[i].right[-1]] for i in ids])
    # (ending, starting): both boundaries joined
    joined = np.linalg.norm(ends[:, None] - starts[None], axis=-1).max(axis=-1)
    joined = joined <= JOINT_TOLERANCE
    np.fill_diagonal(joined, False)
    successors = {
        i: tuple(ids[k] for k in np.flatnonzero(joined[row])) for row, i in enumerate(ids)
    }
    predecessors = {
        i: tuple(ids[k] for k in np.flatnonzero(joined[:, column])) for column, i in enumerate(ids)
    }
    return left_of, right_of, successors, predecessors


def _mitres(normal: np.ndarray) -> np.ndarray:
    """``(S + 1, 2)``: at each node of a polyline whose ``S`` segments have the unit left
    ``normal`` ``(S, 2)``, the mitre (the bisector, scaled to reach each side's parallel at
    distance 1); an end node's is its segment's normal."""
    mitre = np.empty((len(normal) + 1, 2))
    mitre[0], mitre[-1] = normal[0], normal[-1]
    between = normal[:-1] + normal[1:]
    reach = np.einsum("sk,sk->s", between, normal[1:])  # 1 + cos(turn)
    # a node where the line turns back on itself has no mitre: the next normal serves
    mitre[1:-1] = np.where((reach > 0.1)[:, None],
                           between / np.maximum(reach, 0.1)[:, None], normal[1:])  # fmt: skip
    return mitre


class Projection(NamedTuple):
    """Points on a ``RoadFrame``, each ``(N,)``: ``s`` the arc length of the nearest point of
    the reference (m), ``r`` the distance to the right of it (m), ``heading`` the reference's
    there (rad) and ``curvature`` its curvature there (1/m, > 0 turning left)."""

    s: np.ndarray
    r: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray


def curvature(reference: np.ndarray, window: float = CURVATURE_WINDOW) -> np.ndarray:
    """``(P - 1,)`` 1/m: the curvature of polyline ``reference`` ``(P, 2)`` at each segment,
    its heading's turn over ``window`` m of arc around the segment's middle (the heading
    taken as linear between segment middles; the window clipped to the middles' span), over
    that span: exact on an arc, smooth over a map's node-to-node noise."""
    step = np.diff(reference, axis=0)
    length = np.linalg.norm(step, axis=-1)
    heading = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
    middle = np.cumsum(length) - 0.5 * length
    low = np.clip(middle - 0.5 * window, middle[0], middle[-1])
    high = np.clip(middle + 0.5 * window, middle[0], middle[-1])
    span = high - low
    turn = np.interp(high, middle, heading) - np.interp(low, middle, heading)
    return np.where(span > 0.0, turn / np.where(span > 0.0, span, 1.0), 0.0)


@dataclass(frozen=True, eq=False)
class RoadFrame:
    """One carriageway of a map as the world's straight road.

    Attributes:
        reference: ``(P, 2)`` m, the left edge of the carriageway along travel (the left
            boundaries of its leftmost lanelets, in order): the world's ``x`` is the arc
            length along it (a point beyond an end is measured along the end segment's
            line).
        lanelets: the leftmost lanelets the reference follows, in order.
        lane_markings: ``(L + 1,)`` m, the world's ``y`` of the markings of the widest
            cross-section along the reference, ascending from 0 (lane 0 the rightmost);
            ``y = lane_markings[-1] - r`` for a point ``r`` m to the right of the reference.
    """

    reference: np.ndarray
    lanelets: tuple[int, ...]
    lane_markings: np.ndarray

    def project(self, points: np.ndarray) -> Projection:
        """The ``Projection`` of ``points`` ``(N, 2)`` m (local frame) onto the reference.

        A point is on the segment nearest it, at the arc length where the line through it
        along the segment's normal, turned linearly from one node's mitre to the other's,
        meets the segment, and at its distance from the segment's line less the bow of the
        arc of the reference's curvature through the two nodes: so that ``(s, r)`` run on
        smoothly across a node (a point beside a bend neither stalls nor jumps there) and
        are exact on an arc. Beyond an end the end segment's line continues it."""
        points = np.asarray(points, dtype=np.float64)
        start, end = self.reference[:-1], self.reference[1:]
        step = end - start
        length = np.linalg.norm(step, axis=-1)
        unit = step / length[:, None]
        normal = np.stack([-unit[:, 1], unit[:, 0]], axis=-1)  # to the left
        mitre = _mitres(normal)
        arc = np.concatenate([[0.0], np.cumsum(length)])[:-1]
        nearest = self._nearest_segments(points, start, unit, length)
        last = len(length) - 1
        offset = points - start[nearest]
        along = np.einsum("pk,pk->p", offset, unit[nearest]) / length[nearest]
        # just past a node the nearest segment's fraction runs a little beyond 0 or 1; its
        # mitres turn on smoothly there, so the root stands (no hop to the next segment)
        fraction = self._along_mitres(offset, step[nearest], mitre, nearest, along)
        # beyond an end, the end segment's line (its end's mitre is its normal)
        beyond = ((fraction < 0.0) & (nearest == 0)) | ((fraction > 1.0) & (nearest == last))
        fraction = np.where(beyond, along, fraction)
        s = arc[nearest] + fraction * length[nearest]
        bend = curvature(self.reference)[nearest]
        # the road between two nodes is the arc of its curvature through them, which bows
        # k len^2 t (1 - t) / 2 to the right of the chord on a left bend
        bow = (
            0.5
            * bend
            * length[nearest] ** 2
            * np.clip(fraction, 0.0, 1.0)
            * np.clip(1.0 - fraction, 0.0, 1.0)
        )
        r = -np.einsum("pk,pk->p", offset, normal[nearest]) - bow
        turned = (1.0 - fraction[:, None]) * mitre[nearest] + fraction[:, None] * mitre[nearest + 1]
        heading = np.arctan2(-turned[:, 0], turned[:, 1])
        return Projection(s, r, heading, bend)

    @staticmethod
    def _nearest_segments(points, start, unit, length) -> np.ndarray:
        """``(N,)`` int64: the segment nearest each point (the end segments reaching on
        along their lines), in chunks of ``PROJECTION_CHUNK`` points."""
        low, high = np.zeros_like(length), length.copy()
        low[0], high[-1] = -np.inf, np.inf
        nearest = np.empty(len(points), dtype=np.int64)
        for first in range(0, len(points), PROJECTION_CHUNK):
            chunk = slice(first, first + PROJECTION_CHUNK)
            offset = points[chunk, None, :] - start[None]
            along = np.clip(np.einsum("psk,sk->ps", offset, unit), low, high)
            miss = offset - along[..., None] * unit[None]
            nearest[chunk] = np.argmin(np.einsum("psk,psk->ps", miss, miss), axis=1)
        return nearest

    @staticmethod
    def _along_mitres(offset, step, mitre, nearest, along) -> np.ndarray:
        """``(N,)``: the fraction ``t`` of its segment at which each point's line along the
        turned mitre ``m(t) = (1 - t) m_a + t m_b`` meets it, the root of
        ``cross(offset - t step, m(t)) = 0`` nearest the orthogonal ``along``."""

        def cross(u, v):
            return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

        first, turn = mitre[nearest], mitre[nearest + 1] - mitre[nearest]
        a = -cross(step, turn)
        b = cross(offset, turn) - cross(step, first)
        c = cross(offset, first)
        root = np.sqrt(np.maximum(b * b - 4.0 * a * c, 0.0))
        q = -0.5 * (b + np.where(b >= 0.0, root, -root))
        with np.errstate(divide="ignore", invalid="ignore"):
            roots = np.stack([np.where(q != 0.0, c / q, along), np.where(a != 0.0, q / a, np.inf)])
        pick = np.argmin(np.abs(roots - along), axis=0)
        return roots[pick, np.arange(len(along))]


def _connected(lanelet_map: LaneletMap, lanelet: int) -> set[int]:
    """The lanelets reached from ``lanelet`` through successors, predecessors and
    neighbours: its carriageway with the ramps that join or leave it."""
    reached, frontier = {lanelet}, [lanelet]
    while frontier:
        current = frontier.pop()
        linked = [*lanelet_map.successors[current], *lanelet_map.predecessors[current]]
        linked += [side[current] for side in (lanelet_map.left_of, lanelet_map.right_of)
                   if current in side]  # fmt: skip
        for other in linked:
            if other not in reached:
                reached.add(other)
                frontier.append(other)
    return reached


def _left_edges(lanelet_map: LaneletMap, lanelets: set[int]) -> list[list[int]]:
    """The chains of ``lanelets`` without a left neighbour, each the successor of the one
    before (of two, the lower id), from one that succeeds none of them: the left edges of a
    carriageway and of its ramps where they run apart from it."""
    leftmost = {lanelet for lanelet in lanelets if lanelet not in lanelet_map.left_of}
    heads = sorted(
        lanelet
        for lanelet in leftmost
        if not any(before in leftmost for before in lanelet_map.predecessors[lanelet])
    )
    chains, used = [], set()
    for head in [*heads, *sorted(leftmost)]:  # the rest: a ring has no head
        if head in used:
            continue
        chain = [head]
        used.add(head)
        while True:
            following = sorted(set(lanelet_map.successors[chain[-1]]) & leftmost - used)
            if not following:
                break
            chain.append(following[0])
            used.add(following[0])
        chains.append(chain)
    return chains


def _frame_of(lanelet_map: LaneletMap, chain: list[int]) -> RoadFrame:
    """The ``RoadFrame`` along ``chain`` (leftmost lanelets in order of travel)."""
    reference = [lanelet_map.lanelets[chain[0]].left]
    for identifier in chain[1:]:
        left = lanelet_map.lanelets[identifier].left
        joins = np.linalg.norm(left[0] - reference[-1][-1]) <= JOINT_TOLERANCE
        reference.append(left[1:] if joins else left)
    polyline = np.concatenate(reference)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(polyline, axis=0), axis=1) > 1e-6])
    frame = RoadFrame(polyline[keep], tuple(chain), np.zeros(1))
    sections = [lanelet_map.cross_section(identifier) for identifier in chain]
    widest = max(range(len(chain)), key=lambda k: len(sections[k]))
    stretch = frame.project(lanelet_map.lanelets[chain[widest]].left[[0, -1]]).s
    distances = [0.0]
    for identifier in sections[widest]:
        s, r, _, _ = frame.project(lanelet_map.lanelets[identifier].right)
        beside = (s >= stretch[0] - 1e-6) & (s <= stretch[1] + 1e-6)
        distances.append(float(np.median(r[beside] if beside.any() else r)))
    distances = np.asarray(distances)
    if np.any(np.diff(distances) <= 0.0):
        problem = (
            f"the lanes of lanelets {sections[widest]} do not lie side by side to the right "
            f"of the carriageway's left edge (their right boundaries at {distances[1:]} m)"
        )
        raise RecordingError(lanelet_map.path, None, None, problem)
    return RoadFrame(frame.reference, frame.lanelets, distances[-1] - distances[::-1])


def road_frame(
    lanelet_map: LaneletMap,
    lanelet: int,
    path: np.ndarray | None = None,
    heading: np.ndarray | None = None,
) -> RoadFrame:
    """The ``RoadFrame`` of the carriageway of ``lanelet`` (an id of ``lanelet_map``).

    Of the left edges of the lanelets connected to ``lanelet`` (the carriageway's, and a
    ramp's where it runs apart), the one the vehicle of ``path`` ``(P, 2)`` m and ``heading``
    ``(P,)`` rad (its recorded centres and headings, local frame) drives along most: on the
    road to its right and in its direction (without a path, or on a tie, the left edge of
    ``lanelet``'s own cross-section). A truck that enters from an on-ramp so gets the
    carriageway it merges into. The markings are those of the widest cross-section along the
    edge (the first of the widest): each lane's right boundary at the median of its
    distances to the right of the edge beside that cross-section's leftmost lanelet.

    Raises:
        RecordingError: ``lanelet`` is not in the map, or the widest cross-section's lanes
            of the edge chosen (of ``lanelet``'s own, where no edge serves) do not lie side
            by side to the right of it.
    """
    if lanelet not in lanelet_map.lanelets:
        raise RecordingError(lanelet_map.path, None, None, f"no lanelet {lanelet}")
    own = lanelet_map.leftmost(lanelet)
    frames, refused = [], None
    for chain in _left_edges(lanelet_map, _connected(lanelet_map, lanelet)):
        try:
            frames.append(_frame_of(lanelet_map, chain))
        except RecordingError as error:  # another edge of the network may still serve
            refused = error if own in chain else refused
    owns = [frame for frame in frames if own in frame.lanelets]
    if path is None or not frames:
        if not owns:
            raise refused
        return owns[0]

    def driven(frame: RoadFrame) -> tuple[int, bool]:
        s, r, edge_heading, _ = frame.project(path)
        along = np.abs(np.angle(np.exp(1j * (heading - edge_heading)))) < 0.5 * math.pi
        length = float(np.sum(np.linalg.norm(np.diff(frame.reference, axis=0), axis=1)))
        on = (r >= 0.0) & (r <= frame.lane_markings[-1]) & (s >= 0.0) & (s <= length) & along
        return int(on.sum()), own in frame.lanelets

    return max(frames, key=driven)
