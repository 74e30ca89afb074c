"""What the training benchmarks read off a learning curve: the first evaluation at
≥ 90 % success, the one from which success stays there, and the per-variant summary
over seeds (``None`` where a seed never got there)."""

from qpjax.envs import training


def curve(*successes):
    return [{"step": 100 * i, "wall_s": 10.0 * i, "success": s} for i, s in enumerate(successes)]


def test_first_reach_and_held_success():
    flip = training.curve_record(curve(0.0, 1.0, 0.0, 0.95, 0.9), t0=0.0, finished=True)
    assert (flip["steps_to_90"], flip["steps_to_90_held"], flip["final_success"]) == (100, 300, 0.9)
    lost = training.curve_record(curve(0.0, 0.92, 0.5), t0=0.0, finished=True)
    assert (lost["steps_to_90"], lost["steps_to_90_held"]) == (100, None)
    assert training.held_from(curve(0.1, 0.2)) is None


def test_summary_over_seeds_says_null_where_a_seed_missed_the_goal():
    runs = [
        dict(training.curve_record(curve(0.0, 1.0, 0.0, 1.0), 0.0, True), label="a", seed=0),
        dict(training.curve_record(curve(0.0, 0.0, 0.95, 0.97), 0.0, True), label="a", seed=1),
        dict(training.curve_record(curve(0.0, 0.3, 0.5, 0.2), 0.0, True), label="a", seed=2),
        dict(training.curve_record(curve(0.0, 0.95, 0.91), 0.0, True), label="b", seed=0),
        dict(training.curve_record(curve(0.0, 0.5, 0.92), 0.0, True), label="b", seed=1),
        dict(training.curve_record(curve(0.0, 0.1), 0.0, True), label="c", seed=0),
    ]
    summary = training.summarize(runs)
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
    record = dict(training.curve_record(curve(0.0, 1.0), 0.0, True), label="auv-raw", seed=0)
    path = tmp_path / f"ppo_auv_small_{training.device_kind()}.json"
    path.write_text(json.dumps({"runs": [record]}))
    assert train_ppo.main(["--variants", "auv-raw", "--seeds", "0", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "auv-raw seed 0: already recorded" in printed and "skipped" in printed
    assert json.loads(path.read_text())["summary"]["auv-raw"]["steps_to_90_mean"] == 100
