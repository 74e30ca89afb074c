"""What the training benchmarks read off a learning curve: the first evaluation at
≥ 90 % success, the one from which success stays there, and the per-variant summary
over seeds (``None`` where a seed never got there); the env package's import-time
hygiene (importing it patches nothing in jax; the deprecated ``State`` name)."""

import pytest

from benchmarks.learning_curves import held_from, read_off, summarize
from qpjax.envs import training


def curve(*successes):
    return [{"step": 100 * i, "wall_s": 10.0 * i, "success": s} for i, s in enumerate(successes)]


def run(successes, **fields):
    """A trainer's record (raw curve, no read-offs)."""
    return {**fields, "curve": curve(*successes), "wall_s": 10.0 * len(successes), "finished": True}


def test_first_reach_and_held_success():
    flip = read_off(run((0.0, 1.0, 0.0, 0.95, 0.9)))
    assert (flip["steps_to_90"], flip["steps_to_90_held"], flip["final_success"]) == (100, 300, 0.9)
    lost = read_off(run((0.0, 0.92, 0.5)))
    assert (lost["steps_to_90"], lost["steps_to_90_held"], lost["wall_s_to_90"]) == (100, None, 10.0)
    assert held_from(curve(0.1, 0.2)) is None
    # the result files' key order: the read-offs right after the curve
    assert list(read_off(run((0.5,), label="a", seed=0))) == [
        "label",
        "seed",
        "curve",
        "steps_to_90",
        "wall_s_to_90",
        "steps_to_90_held",
        "final_success",
        "wall_s",
        "finished",
    ]
    assert read_off(run(()))["final_success"] is None


@pytest.mark.parametrize("with_read_offs", [False, True])
def test_summary_over_seeds_says_null_where_a_seed_missed_the_goal(with_read_offs):
    runs = [
        run((0.0, 1.0, 0.0, 1.0), label="a", seed=0),
        run((0.0, 0.0, 0.95, 0.97), label="a", seed=1),
        run((0.0, 0.3, 0.5, 0.2), label="a", seed=2),
        run((0.0, 0.95, 0.91), label="b", seed=0),
        run((0.0, 0.5, 0.92), label="b", seed=1),
        run((0.0, 0.1), label="c", seed=0),
    ]
    if with_read_offs:
        runs = [read_off(r) for r in runs]
    summary = summarize(runs)
    a = summary["a"]
    assert a["seeds"] == [0, 1, 2] and a["not_reached"] == 1 and a["not_held"] == 1
    # a budget is no time to 90 %: the mean and max are unknown, the min is the best seed's
    assert (a["steps_to_90_mean"], a["steps_to_90_min"], a["steps_to_90_max"]) == (None, 100, None)
    assert a["wall_s_to_90_mean"] is None and a["steps_to_90_held_mean"] is None
    assert (a["final_success_min"], a["final_success_max"]) == (0.2, 1.0)
    b = summary["b"]
    assert (b["steps_to_90_mean"], b["steps_to_90_min"], b["steps_to_90_max"]) == (150, 100, 200)
    assert b["wall_s_to_90_mean"] == 15.0 and b["steps_to_90_held_mean"] == 150
    c = summary["c"]  # never reached: no number at all
    assert c["steps_to_90_min"] is None and c["wall_s_to_90_mean"] is None and c["not_reached"] == 1


def test_training_runners_write_outside_the_committed_results(tmp_path, capsys):
    """A first try cannot rewrite the committed results; a (variant, seed) already
    recorded is skipped, and the runner says so."""
    import json
    from pathlib import Path

    from benchmarks import common, train_apg, train_ppo

    for runner in (train_ppo, train_apg):
        out = Path(runner.parser().parse_args([]).out).resolve()
        assert common.RESULTS.resolve() not in (out, *out.parents)
        assert runner.parser().parse_args(["--out", "benchmarks/results"]).out == "benchmarks/results"
    record = read_off(run((0.0, 1.0), label="auv-raw", seed=0))
    path = tmp_path / f"ppo_auv_small_{training.device_kind()}.json"
    path.write_text(json.dumps({"runs": [record]}))
    assert train_ppo.main(["--variants", "auv-raw", "--seeds", "0", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "auv-raw seed 0: already recorded" in printed and "skipped" in printed
    assert json.loads(path.read_text())["summary"]["auv-raw"]["steps_to_90_mean"] == 100


def test_a_run_tag_is_one_argument_with_or_without_its_dash():
    """``--tag 8envs`` parses (a value starting with '-' is read by argparse as an
    option: ``--tag -8envs`` exits with a usage error), and both spellings give
    the label ``shac-arm3-twist-8envs``; no tag, no trailing dash."""
    import pytest

    from benchmarks import train_apg

    assert train_apg.parser().parse_args(["--tag", "8envs"]).tag == "8envs"
    with pytest.raises(SystemExit):
        train_apg.parser().parse_args(["--tag", "-8envs"])
    for tag in ("8envs", "-8envs"):
        assert train_apg.run_label("shac", "arm3-twist", tag) == "shac-arm3-twist-8envs"
    assert train_apg.run_label("apg", "auv-twist") == "apg-auv-twist"


@pytest.mark.slow  # a new process importing brax
def test_importing_the_brax_wrappers_patches_nothing(python_process):
    """``ensure_brax_compat`` is called by the trainer, not at import; once called,
    ``jax.device_put_replicated`` gives a stacked copy per device."""
    python_process(
        "import jax; had = hasattr(jax, 'device_put_replicated'); import qpjax.envs.brax_training; "
        "assert hasattr(jax,'device_put_replicated') == had"
    )
    # as on jax >= 0.11 (the name gone): importing leaves it gone, the call puts back the replacement
    python_process(
        "import jax, numpy as np\n"
        "getattr(jax, '_deprecations', {}).pop('device_put_replicated', None)\n"
        "assert not hasattr(jax, 'device_put_replicated')\n"
        "from qpjax.envs import brax_training\n"
        "assert not hasattr(jax, 'device_put_replicated')\n"
        "brax_training.ensure_brax_compat()\n"
        "x = np.arange(6.0).reshape(2, 3)\n"
        "y = jax.device_put_replicated(x, jax.devices())\n"
        "np.testing.assert_array_equal(np.asarray(y), np.stack([x] * len(jax.devices())))"
    )
    import warnings

    import jax
    import numpy as np

    from qpjax.envs.brax_training import ensure_brax_compat

    ensure_brax_compat()
    x = np.arange(6.0).reshape(2, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # jax < 0.11's own, deprecated
        replicate = jax.device_put_replicated
        assert callable(replicate)
        stacked = replicate(x, jax.devices())
    np.testing.assert_array_equal(np.asarray(stacked), np.stack([x] * len(jax.devices())))


def test_brax_state_replicated_on_the_pmap_axis_compiles_each_function_once():
    """brax's PPO replicates its training state, then calls pmapped functions on
    it and on their own outputs. Inside ``replicated_on_pmap_axis`` the
    replicated state carries the sharding of a pmapped function's outputs, so
    three calls compile once (jax 0.9's own ``device_put_replicated``, on
    another mesh axis, compiles twice); the same values; after the block jax's
    function (or its absence) is back."""
    import warnings

    import jax
    import jax.numpy as jnp
    import numpy as np

    from qpjax.envs.brax_training import replicated_on_pmap_axis

    compiles = []

    def listener(name, duration, **kwargs):
        if name == "/jax/core/compile/backend_compile_duration":
            compiles.append(name)

    def calls(replicate):
        f = jax.pmap(lambda t: jax.tree.map(lambda a: jnp.sin(a) * 2.0 + 1.0, t), axis_name="i")
        x = replicate({"a": np.arange(3.0), "b": np.ones((2, 2))}, jax.local_devices())
        del compiles[:]
        y = f(x)
        f(f(y))
        return len(compiles), y

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # jax < 0.11's own, deprecated
        before = getattr(jax, "device_put_replicated", None)
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        with replicated_on_pmap_axis():
            n, y = calls(jax.device_put_replicated)
        assert n == 1
        np.testing.assert_allclose(np.asarray(y["a"][0]), np.sin(np.arange(3.0)) * 2.0 + 1.0)
        assert getattr(jax, "device_put_replicated", None) is before
        if before is not None:  # the trap it avoids
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                assert calls(before)[0] == 2
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def test_env_state_is_envstate_and_state_is_its_deprecated_name():
    import qpjax.envs
    import qpjax.envs.state

    for module in (qpjax.envs, qpjax.envs.state):
        with pytest.warns(DeprecationWarning, match="EnvState"):
            assert module.State is qpjax.envs.EnvState
    assert "State" not in qpjax.envs.__all__ and "EnvState" in qpjax.envs.__all__


def test_results_of_one_process_per_seed_merge_into_one_file(tmp_path):
    """``benchmarks.merge_runs``: every (label, seed) once, the last input's where
    two give it, the runs already in the output kept, the summary over them all."""
    import json

    from benchmarks.merge_runs import main

    def result(path, *runs):
        env = {"device": "cpu:cpu", "cpu_count": 16}
        path.write_text(json.dumps({"environment": env, "summary": {}, "runs": [read_off(r) for r in runs]}))
        return str(path)

    out = tmp_path / "merged.json"
    result(out, run((0.0, 0.2), label="old", seed=0), run((0.0, 0.3), label="a", seed=1))
    a0 = result(tmp_path / "a0.json", run((0.0, 1.0, 1.0), label="a", seed=0))
    a1 = result(tmp_path / "a1.json", run((0.0, 0.5, 0.95), label="a", seed=1))
    a0_again = result(tmp_path / "a0b.json", run((0.0, 0.0, 0.92), label="a", seed=0))
    assert main([str(out), a0, a1, a0_again]) == 0
    merged = json.loads(out.read_text())
    assert [(r["label"], r["seed"]) for r in merged["runs"]] == [("a", 0), ("a", 1), ("old", 0)]
    assert [r["steps_to_90"] for r in merged["runs"][:2]] == [200, 200]  # seed 0 from the last file, seed 1 replaced
    assert merged["summary"]["a"]["seeds"] == [0, 1] and merged["summary"]["old"]["not_reached"] == 1
    assert merged["environment"] == {"device": "cpu:cpu", "cpu_count": 16}  # the existing file's
    assert (tmp_path / "merged.png").exists()
    fresh = tmp_path / "fresh.json"
    assert main([str(fresh), a0, a1]) == 0
    assert json.loads(fresh.read_text())["environment"]["processes"] == 2
