"""Domain randomization (jaxrl_cc.envs.randomize, jaxrl_cc.envs.boxes) and the absolute masses and frictions of `Perturbation`.

Cost: pure-JAX toy tasks, Walker2d's reset (no physics step) and one small MJX program (kinematics and
collision, ~2 s on a CPU) for how the floor's friction reaches the contacts.
"""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.envs import boxes, perturb, randomize, robustness
from jaxrl_cc.runs import checkpoint, folder as runs, policy_io, runner
from jaxrl_cc.training import inloop_eval
from jaxrl_cc.envs._mjx import mjx
from jaxrl_cc.algos import td3
from jaxrl_cc.envs.point_mass import PointMass
from jaxrl_cc.envs.wrappers import AutoReset
from jaxrl_cc.runs.spec import RunSpec
from jaxrl_cc.training.train import make_train, state_axes
from tests.test_robustness import PerturbedPointMass

ALL_SCALARS = ["mass_scale=0.5:2", "friction_scale=0.2:1.5", "actuator_scale=0.3:1", "obs_noise=0:0.3",
               "action_noise=0:0.5", "push_impulse=0:10", "push_rate=0.5:2", "init_noise=1:9"]


def _bounds(rz):
    return {name: (lo, hi) for name, lo, hi in rz.box}


def _equal(x, y) -> bool:
    x, y = np.asarray(x), np.asarray(y)
    return np.array_equal(x, y, equal_nan=bool(np.issubdtype(x.dtype, np.inexact)))


def _same(a, b) -> bool:
    """Two pytrees are equal bit for bit, NaN where NaN (and have the same structure)."""
    return (jax.tree.structure(a) == jax.tree.structure(b)
            and all(_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b))))


def test_presets_hold_every_cell_of_the_study_grid():
    strong, mild = randomize.PRESETS["strong"], randomize.PRESETS["mild"]
    assert strong.fields_per_reset == 1 and mild.fields_per_reset is None
    for sp in robustness.SUITE.values():
        lo, hi = _bounds(strong)[sp.field]
        for s in sp.severities:  # nominal (severity 0) and every perturbed cell of the grid
            assert lo - 1e-9 <= sp.value(s) <= hi + 1e-9, (sp.name, s)
        assert sp.value(sp.severities[-1]) == pytest.approx(lo if sp.sign < 0 else hi)
        mlo, mhi = _bounds(mild)[sp.field]
        assert lo <= mlo <= mhi <= hi and sp.base in (mlo, mhi)
    assert _bounds(strong)["friction_scale"] == (0.1, 1.0)  # the rounding of 1 - 0.9 is not recorded


def test_randomized_reset_draws_within_the_ranges_differently_per_env_and_key():
    rz = randomize.resolve(None, ALL_SCALARS)
    env = PointMass(max_episode_steps=2)
    wrapped = AutoReset(env, rz.sampler(env))
    reset = jax.jit(jax.vmap(wrapped.reset))
    a = reset(jax.random.split(jax.random.PRNGKey(0), 64)).env_state.perturbation
    again = reset(jax.random.split(jax.random.PRNGKey(0), 64)).env_state.perturbation
    other = reset(jax.random.split(jax.random.PRNGKey(1), 64)).env_state.perturbation
    assert _same(a, again)  # keyed: the same keys draw the same perturbations
    for name, (lo, hi) in _bounds(rz).items():
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(other, name))
        assert x.shape == (64,) and (x >= lo).all() and (x <= hi).all(), name
        assert len(np.unique(x)) == 64 and not np.array_equal(x, y), name  # per env, and per key
        assert x.min() < lo + 0.2 * (hi - lo) and x.max() > hi - 0.2 * (hi - lo), name  # spread over the range
    # each auto-reset draws again; the perturbation stays for the whole episode
    state = jax.vmap(wrapped.reset)(jax.random.split(jax.random.PRNGKey(2), 8))
    step = jax.jit(jax.vmap(wrapped.step))
    first = state.env_state.perturbation
    state = step(state, jnp.zeros((8, 2)))
    assert _same(state.env_state.perturbation, first)
    state = step(state, jnp.zeros((8, 2)))  # the 2-step time limit: every env starts a new episode
    assert (np.asarray(state.episode_done) == 1).all()
    assert (np.asarray(state.env_state.perturbation.mass_scale) != np.asarray(first.mass_scale)).all()


def test_fields_per_reset_draws_that_many_ranges_and_keeps_the_others_nominal():
    rz = randomize.resolve("strong")
    env = PointMass()
    pert = jax.vmap(randomize.draw, in_axes=(None, 0))(rz.sampler(env), jax.random.split(jax.random.PRNGKey(3), 200))
    nominal = perturb.neutral()
    moved = np.stack([np.asarray(getattr(pert, f)) != np.asarray(getattr(nominal, f)) for f, _ in rz.sampler(env).dims])
    assert (moved.sum(0) == 1).all()  # one field per reset ...
    assert (moved.sum(1) > 10).all()  # ... and every field in turn
    two = randomize.resolve("strong", fields_per_reset=2)
    assert two.fields_per_reset == 2 and two.box == rz.box


def test_zero_width_ranges_equal_nominal_bit_for_bit(walker):
    neutral = perturb.neutral()
    at_nominal = [f"{f}={float(getattr(neutral, f))}" for f in boxes.SCALARS]
    env = PointMass()
    assert _same(randomize.draw(randomize.resolve(None, at_nominal).sampler(env), jax.random.PRNGKey(0)), neutral)
    # on Walker2d, with absolute fields at the model's values: the same reset as the neutral perturbation's
    rz = randomize.resolve(None, at_nominal + [f"body_mass[1]={float(walker.model.body_mass[1])}",
                                               f"geom_friction[0]={float(walker.model.geom_friction[0, 0])}"])
    sampler = rz.sampler(walker)
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    drawn = jax.jit(jax.vmap(AutoReset(walker, sampler).reset))(keys).env_state
    plain = jax.jit(jax.vmap(AutoReset(walker).reset))(keys, perturb.batch(sampler.nominal, 3)).env_state
    assert _same(drawn, plain)
    np.testing.assert_array_equal(drawn.perturbation.body_mass[0], walker.model.body_mass)
    # wider initial noise is drawn before the reset uses it
    wide = randomize.resolve(None, ["init_noise=10:10"]).sampler(walker)
    spread = jax.jit(jax.vmap(AutoReset(walker, wide).reset))(keys).env_state.data.qvel
    np.testing.assert_allclose(spread, 10 * np.asarray(plain.data.qvel), rtol=1e-5, atol=1e-7)
    # and through auto-resets, with the same key streams: a randomized wrapper at zero width is the plain one
    env = PerturbedPointMass(max_episode_steps=3)
    zero = AutoReset(env, randomize.resolve(None, at_nominal).sampler(env))
    plain = AutoReset(env)

    @jax.jit
    def both(keys):  # 8 steps, across two auto-resets (3-step episodes)
        a, b = jax.vmap(zero.reset)(keys), jax.vmap(plain.reset)(keys, perturb.batch(neutral, 4))
        step = lambda c, _: ((jax.vmap(zero.step)(c[0], jnp.full((4, 2), 0.7)),  # noqa: E731
                              jax.vmap(plain.step)(c[1], jnp.full((4, 2), 0.7))), c[0].episode_done)
        return jax.lax.scan(step, (a, b), None, length=8)

    (a, b), done = both(jax.random.split(jax.random.PRNGKey(6), 4))
    assert _same(a, b) and float(done.sum()) == 8  # 2 auto-resets in each of the 4 envs


def test_randomized_training_is_keyed_and_evaluates_nominally():
    """A randomized off-policy run twice from one key: the same state bit for bit; its envs carry draws, and
    in-loop evaluation episodes start from the nominal perturbation."""
    from jaxrl_cc.training.train import OffPolicyTrainConfig

    env, config = PointMass(), td3.Config(hidden_sizes=(8,))
    tc = OffPolicyTrainConfig(total_env_steps=96, num_envs=4, updates_per_step=1, batch_size=8, buffer_size=64,
                     learning_starts=16, eval_every=32, num_eval_episodes=2, eval_steps=5)
    rz = randomize.resolve("strong")
    tr = make_train(td3, env, rz.sampler(env))
    run = jax.jit(lambda k: tr.train(k, config, tc))
    (ts, metrics), (again, _) = run(jax.random.PRNGKey(0)), run(jax.random.PRNGKey(0))
    assert _same(ts, again) and np.isfinite(np.asarray(metrics["eval_return"])).all()
    pert = ts.env_state.env_state.perturbation
    assert len(np.unique(np.asarray(pert.mass_scale))) > 1 or len(np.unique(np.asarray(pert.push_impulse))) > 1
    # in-loop evaluation episodes start nominal, with the training envs' perturbation structure
    wrapped = AutoReset(env, rz.sampler(env))
    episodes = inloop_eval._episodes(wrapped, jax.random.split(jax.random.PRNGKey(1), 3), ts.env_state)
    assert _same(episodes.env_state.perturbation, perturb.batch(perturb.neutral(), 3))


def test_absolute_masses_and_frictions_replace_the_models_values(walker):
    model = walker.model
    mass = np.asarray(model.body_mass).copy()
    mass[1] = 0.1
    fric = np.asarray(model.geom_friction[:, 0]).copy()
    fric[0] = 4.0
    absolute = dict(body_mass=jnp.asarray(mass), geom_friction=jnp.asarray(fric))
    m = perturb.apply_to_model(model, perturb.neutral().replace(**absolute))
    np.testing.assert_array_equal(m.body_mass, np.asarray(mass, np.float32))  # absolute, in kg
    np.testing.assert_array_equal(m.body_inertia, model.body_inertia)  # RRLS sets the mass alone
    np.testing.assert_array_equal(m.geom_friction[0], [4.0, *np.asarray(model.geom_friction[0, 1:])])
    np.testing.assert_array_equal(m.geom_friction[1:], model.geom_friction[1:])
    scaled = perturb.apply_to_model(model, perturb.Perturbation(mass_scale=2.0, friction_scale=0.5, **absolute))
    np.testing.assert_allclose(scaled.body_mass, 2 * mass, rtol=1e-6)  # the scales multiply the absolute values
    np.testing.assert_allclose(scaled.geom_friction[0, 0], 2.0, rtol=1e-6)
    with pytest.raises(ValueError, match="Perturbation.body_mass must be >= 0"):
        perturb.Perturbation(body_mass=-jnp.ones(8)).validate()


def test_the_floor_friction_reaches_a_contact_as_the_larger_of_its_two_geoms(walker):
    """MuJoCo's contact takes the larger friction of its geoms: on v5 (feet 1.9, other bodies 0.9) a floor
    below 0.9 changes no contact at all, the feet's only above 1.9 (the RRLS sets, docs/environment.md)."""
    z = np.load(os.path.join(os.path.dirname(__file__), "..", "benchmarks", "data", "gym_reference.npz"))
    sampler = randomize.resolve(None, ["geom_friction[0]=0.1:4"]).sampler(walker)
    floors = jnp.array([0.1, 0.7, 1.5, 4.0])
    perts = boxes.at(floors[:, None], sampler.dims, sampler.nominal)

    def contacts(pert):
        model = perturb.apply_to_model(walker.model, pert)
        data = mjx.make_data(model).replace(qpos=jnp.asarray(z["qpos"][0], jnp.float32),
                                            qvel=jnp.asarray(z["qvel"][0], jnp.float32))
        d = mjx.collision(model, mjx.kinematics(model, data))
        c = getattr(d, "_impl", d).contact
        return c.friction[:, 0], c.geom

    friction, geoms = jax.jit(jax.vmap(contacts))(perts)
    friction, other = np.asarray(friction), np.asarray(geoms[0, :, 1])
    assert (np.asarray(geoms[:, :, 0]) == 0).all()  # every contact candidate is with the floor
    own = np.asarray(walker.model.geom_friction[other, 0])
    assert set(np.unique(own)) == {np.float32(0.9), np.float32(1.9)}
    for floor, row in zip(np.asarray(floors), friction):
        np.testing.assert_array_equal(row, np.maximum(own, floor))
    np.testing.assert_array_equal(friction[0], friction[1])  # 0.1 and the nominal 0.7: the same contacts


@pytest.mark.parametrize("args, match", [
    (dict(randomize="wild"), r"--randomize 'wild' is not a preset; allowed: none, mild, strong"),
    (dict(randomize_range=("mass_scale=2:1",)), r"mass_scale=2:1 has low > high; allowed: LOW <= HIGH"),
    (dict(randomize_range=("gravity=1:2",)), r"unknown perturbation field 'gravity'; allowed: mass_scale"),
    (dict(randomize_range=("mass_scale=0:1",)), r"mass_scale=0:1 is out of range; allowed: mass_scale > 0"),
    (dict(randomize_range=("mass_scale",)), r"--randomize-range expects FIELD=LOW:HIGH"),
    (dict(randomize_range=("body_mass[1]=1:2",)), r"body_mass\[1\] needs a MuJoCo env .*PointMass has none"),
    (dict(randomize="strong", randomize_fields=9), r"--randomize-fields 9 is invalid; allowed: an int in 1\.\.7"),
    (dict(randomize_fields=1), r"--randomize-fields needs ranges to draw from"),
])
def test_bad_randomization_is_named(tmp_path, args, match):
    with pytest.raises(ValueError, match=match):
        runner.resolve(RunSpec(algo="td3", preset="cheap", run_dir=str(tmp_path), **args))


def test_index_out_of_the_model_is_named(walker):
    with pytest.raises(ValueError, match=r"body_mass\[0\] is not in Walker2d's model; allowed: body_mass\[1\] to "
                                         r"body_mass\[7\]"):
        randomize.resolve(None, ["body_mass[0]=1:2"]).sampler(walker)
    with pytest.raises(ValueError, match=r"geom_friction\[8\] is not in Walker2d's model; allowed: geom_friction\[0\]"):
        randomize.resolve(None, ["geom_friction[8]=1:2"]).sampler(walker)


def test_config_json_records_the_ranges_and_resume_continues_them(tmp_path):
    run_dir = str(tmp_path / "run")
    plan = runner.resolve(RunSpec(algo="td3", preset="cheap", num_seeds=1, run_dir=run_dir, randomize="mild",
                                  randomize_range=("mass_scale=0.5:1.5",)))
    recorded = plan.resolved["randomization"]
    assert recorded["preset"] == "mild" and recorded["ranges"]["mass_scale"] == [0.5, 1.5]
    assert recorded["ranges"]["push_impulse"] == [0.0, 2.5] and recorded["fields_per_reset"] is None
    assert plan.resolved["args"]["randomize_range"] == ["mass_scale=0.5:1.5"]
    # a run folder with a checkpoint of its initial state, whose config.json holds other ranges than the preset's
    recorded["ranges"]["obs_noise"] = [0.0, 0.01]
    runs.write_config(run_dir, plan.resolved)
    tr = make_train(td3, plan.env, plan.randomization)
    init = lambda k: tr.init(k, plan.config, plan.tc)  # noqa: E731
    ts = jax.vmap(init, out_axes=state_axes(jax.eval_shape(init, jax.random.PRNGKey(0))))(plan.keys)
    checkpoint.save_train_state(os.path.join(run_dir, runs.CHECKPOINT), ts, jax.random.PRNGKey(0),
                                meta={"chunks_done": 1, "train_s": 0.0, "wall_s": 0.0}, step=1)
    # the run's state, perturbations of its envs included, loads back (what the study and the renderer read)
    *_, restored = policy_io.load_run(run_dir)
    np.testing.assert_array_equal(restored.env_state.env_state.perturbation.mass_scale,
                                  ts.env_state.env_state.perturbation.mass_scale)
    resumed = runner.resolve(RunSpec(resume=run_dir))
    assert resumed.resolved["randomization"] == recorded  # the saved ranges, not the preset's of today
    np.testing.assert_array_equal(resumed.randomization.high[3], np.float32(0.01))
    with open(os.path.join(run_dir, runs.CONFIG)) as f:
        saved = json.load(f)
    with pytest.raises(ValueError, match="--resume: randomization differs from the saved run"):
        runs.check_same_run(saved, {**saved, "randomization": None})
