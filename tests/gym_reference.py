"""Reference transitions from Gymnasium's CPU `Walker2d-v5` (float64 MuJoCo): `jaxrl_cc.evaluation.conformance`'s."""

from jaxrl_cc.evaluation.conformance import collect_states, load_state, step_from  # noqa: F401
