"""Training: the replay and rollout loops (`loops`), the off- and on-policy `make_train`, in-loop evaluation, presets.
Imports common, envs and algos; `evaluate` is the deterministic rollout every evaluation of a policy uses.
"""
