"""The docs that claim to be complete are: every configuration field in docs/parameters.md,
every module in docs/architecture.md."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import marl_highway
import policies
from coupling.dmpc import DMPCConfig
from coupling.tuning import PredictorTuning

ROOT = Path(__file__).resolve().parent.parent
world = marl_highway
CONFIGURATIONS = (
    world.RoadConfig, world.TruckConfig, world.CarConfig, world.EnvConfig, world.CostWeights,
    world.RewardConfig, world.DriverDistribution, policies.IDMConfig, world.ScenarioConfig,
    policies.MPCConfig, policies.DecisionConfig, DMPCConfig, PredictorTuning,
)  # fmt: skip


def sections(text: str) -> dict[str, str]:
    """``## `Name` ...`` headings to the text under them (up to the next ``## ``)."""
    parts = re.split(r"^## ", text, flags=re.MULTILINE)
    named = {}
    for part in parts[1:]:
        match = re.match(r"`(\w+)`", part)
        if match:
            named[match.group(1)] = part
    return named


def test_every_configuration_field_is_in_its_section_of_parameters_md():
    named = sections((ROOT / "docs" / "parameters.md").read_text())
    missing = []
    for config in CONFIGURATIONS:
        section = named.get(config.__name__)
        if section is None:
            missing.append(f"section {config.__name__}")
            continue
        for field in dataclasses.fields(config):
            if f"`{field.name}`" not in section:
                missing.append(f"{config.__name__}.{field.name}")
    assert missing == []


def test_every_module_is_in_architecture_md():
    text = (ROOT / "docs" / "architecture.md").read_text()
    modules = []
    for package in ("marl_highway", "policies", "coupling"):
        for path in sorted((ROOT / package).rglob("*.py")):
            modules.append(path.relative_to(ROOT / package).as_posix())
            if f"`{modules[-1]}`" not in text:
                modules[-1] = f"missing: {package}/{modules[-1]}"
    assert [m for m in modules if m.startswith("missing")] == []
