"""A trained policy outside JAX: load an exported file (ONNX or numpy) and play it in Gymnasium's own MuJoCo env.
Imports jaxrl_cc.common (which imports no jax), numpy, gymnasium, mujoco and onnxruntime, never jax.

`tests/test_deploy.py` checks it in a fresh process; the `deploy` extra lists what it needs
(docs/deploy.md: installing it on a machine without JAX).
`policy`: `load(path)` -> a `DeployedPolicy`; `play`: the Gymnasium loop; `run`: the command line.
"""
