"""A trained policy outside JAX: load an exported file (ONNX or numpy) and play it in Gymnasium's own MuJoCo env.

Imports numpy, gymnasium, mujoco and onnxruntime only, never jax nor a jaxrl_cc module outside this
package (`tests/test_deploy.py` checks it in a fresh process); the `deploy` extra lists what it needs
(docs/deploy.md: installing it on a machine without JAX).
`policy`: `load(path)` -> a `DeployedPolicy`; `play`: the Gymnasium loop; `run`: the command line.
"""
