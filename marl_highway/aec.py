"""The AEC view of the highway: PettingZoo's turn-taking conversion of the parallel env,
with each agent's action checked on its own turn, so that a bad action is refused where it
is given and the env stays as it was."""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper


class CheckedTurns(parallel_to_aec_wrapper):
    """``parallel_to_aec_wrapper`` whose ``step`` checks the acting agent's action first
    (``HighwayEnv.check_action``): a NaN, a wrong shape or non-numbers raise on that turn,
    not on the last agent's, and nothing is recorded."""

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if not (self.terminations.get(agent) or self.truncations.get(agent)):
            self.env.check_action(agent, action)
        super().step(action)


def aec_env(parallel: Any) -> OrderEnforcingWrapper:
    """``parallel`` (a ``HighwayEnv``) as a PettingZoo AEC env with checked turns."""
    return OrderEnforcingWrapper(CheckedTurns(parallel))
