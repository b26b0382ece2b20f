"""Filmstrips of the study's runs on Gymnasium tasks: each algorithm's median seed, nominal and under pushes."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from jaxrl_cc.evaluation import render
from jaxrl_cc.study import interface


def median_program(returns) -> int:
    """The program (seed) whose mean nominal return is the median one: `returns [S, P, E]`, cell 0 nominal.

    With an even number of seeds, the lower of the two middle seeds.
    """
    per_seed = np.asarray(returns, float)[:, 0].mean(axis=-1)
    return int(np.argsort(per_seed, kind="stable")[(len(per_seed) - 1) // 2])


def render_filmstrips(run_dir: str, out: str, returns, push: float = 10.0, num_steps: int = 1000,
                      width: int = 320, height: int = 240) -> dict[str, Any]:
    """Filmstrips (and videos) of the run's median seed, nominal and under pushes, under OUT/filmstrips.

    Returns {"program", "label", "nominal": {...}, "push": {...}} with paths relative to `out`,
    or {"error": message} when no OpenGL context can be made (the report says so; nothing else fails).
    """
    program = median_program(returns)
    cfg = interface.read_config(run_dir)
    label = cfg["labels"][program]
    res: dict[str, Any] = {"program": program, "label": label}
    folder = os.path.join(out, "filmstrips")
    render.make_perturbation("push", push)  # a bad severity fails before the checkpoint is read
    algo, config, env, actor_params = interface.load_actor_params(run_dir)  # once, for both episodes
    policy = interface.program_policy(algo, config, actor_params, program)
    try:
        for key, pert, sev in (("nominal", None, 0.0), ("push", "push", push)):
            r = render.render_policy(policy, env, folder, f"{cfg['algo']}_{label}", pert, sev, num_steps,
                                     width, height, progress=False)
            res[key] = {"filmstrip": os.path.relpath(r.filmstrip, out), "video": os.path.relpath(r.video, out),
                        "return": r.episode_return, "length": r.episode_length, "fell": r.terminated}
    except render.RenderUnavailable as err:
        return {"error": str(err)}
    return res
