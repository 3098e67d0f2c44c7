"""An agent of a skill that declares its own parameter model (for tests/core/test_params.py)."""

from pydantic import Field

from isac_arch.agent import Agent
from isac_arch.params import AgentParams


class GainParams(AgentParams):
    gain: float = Field(1.0, gt=0, le=10)


class GainAgent(Agent):
    role = "test: an agent with declared params"
    params_model = GainParams
