"""What the training benchmarks read off a learning curve: the first evaluation at
≥ 90 % success, the one from which success stays there, and the per-variant summary
over seeds (budget for a seed that never got there)."""

from qpjax.envs import training


def curve(*successes):
    return [{"step": 100 * i, "wall_s": 10.0 * i, "success": s} for i, s in enumerate(successes)]


def test_first_reach_and_held_success():
    flip = training.curve_record(curve(0.0, 1.0, 0.0, 0.95, 0.9), t0=0.0, finished=True)
    assert (flip["steps_to_90"], flip["steps_to_90_held"], flip["final_success"]) == (100, 300, 0.9)
    lost = training.curve_record(curve(0.0, 0.92, 0.5), t0=0.0, finished=True)
    assert (lost["steps_to_90"], lost["steps_to_90_held"]) == (100, None)
    assert training.held_from(curve(0.1, 0.2)) is None


def test_summary_over_seeds_counts_a_missed_seed_as_the_budget():
    runs = [
        dict(training.curve_record(curve(0.0, 1.0, 0.0, 1.0), 0.0, True), label="a", seed=0),
        dict(training.curve_record(curve(0.0, 0.0, 0.95, 0.97), 0.0, True), label="a", seed=1),
        dict(training.curve_record(curve(0.0, 0.3, 0.5, 0.2), 0.0, True), label="a", seed=2),
    ]
    s = training.summarize(runs)["a"]
    assert s["seeds"] == [0, 1, 2] and s["not_reached"] == 1 and s["not_held"] == 1
    assert s["steps_to_90_mean"] == (100 + 200 + 300) / 3  # seed 2 counts as the 300-step budget
    assert s["steps_to_90_held_mean"] == (300 + 200 + 300) / 3
    assert (s["final_success_min"], s["final_success_max"]) == (0.2, 1.0)
