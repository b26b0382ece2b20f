"""Write `benchmarks/data/gym_reference.npz`: Gymnasium Walker2d-v5 one-step transitions (CPU, float64).

States come from Gymnasium rollouts under varied actions (`jaxrl_cc.conformance.collect_states`); each is
loaded with a zero solver warm start and stepped once. Used by bench_env.py on machines
without gymnasium. `python experiments/make_gym_reference.py [N]`
"""

import os
import sys

import numpy as np

from jaxrl_cc import conformance as ref

n = int(sys.argv[1]) if len(sys.argv) > 1 else 256
s = ref.collect_states(n, seed=11)
obs, rew, term = [], [], []
for i in range(n):
    o, r, t, _ = ref.step_from(s["qpos"][i], s["qvel"][i], s["action"][i][None])
    obs.append(o[0]), rew.append(r[0]), term.append(t[0])
np.savez_compressed(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks", "data", "gym_reference.npz"), qpos=s["qpos"], qvel=s["qvel"], action=s["action"],
                    obs=np.stack(obs), reward=np.asarray(rew), terminated=np.asarray(term, np.float32))
print("wrote", n, "states; terminated:", int(np.sum(term)))
