import json

import numpy as np
import pytest

from rompla.bench import pipeline
from rompla.sweeps.executor import LocalExecutor


def test_a_row_counts_all_interaction_and_scores_copies(mountain_car_learned):
    row = pipeline.learn_one("mountain-car", 0, 2, 1)
    # scoring the curve's copies changes nothing: the run is `rompla learn`'s, to the step
    learned = json.loads((mountain_car_learned / "summary.json").read_text())
    assert row["total_s"] == learned["real_interaction_s"]
    assert row["phase2_episodes"] == learned["phase2_episodes"] and row["learned"]
    assert row["total_s"] == pytest.approx(row["phase1_s"] + row["phase2_s"])
    assert row["env_steps"] == round(row["total_s"] / 1.0)  # the car's dt is 1 s
    # a point after phase 1, then one after each episode, at the interaction so far
    curve = row["curve"]
    assert [p["phase2_episode"] for p in curve] == list(range(row["phase2_episodes"] + 1))
    x = [p["interaction_s"] for p in curve]
    assert x[0] == row["phase1_s"] and x[-1] == pytest.approx(row["total_s"])
    assert np.all(np.diff(x) > 0)
    assert all(0.0 <= p["success"] <= 1.0 for p in curve)
    assert 0.0 <= row["final"]["success"] <= 1.0


def _fake(task, seed, episodes, curve_episodes, settings_path=None):
    total = 10.0 * (seed + 1)
    return {
        "task": task,
        "seed": seed,
        "learned": seed != 1,
        "phase1_s": total / 2,
        "phase2_s": total / 2,
        "total_s": total,
        "env_steps": int(total),
        "phase1_iterations": 1,
        "phase2_episodes": 1,
        "wall_s": 1.0,
        "curve": [{"interaction_s": total, "phase2_s": total / 2, "success": 1.0}],
        "final": {"success": seed / 10},
    }


def test_medians_and_a_resumed_run(tmp_path):
    rows = tmp_path / "rows.jsonl"
    kwargs = dict(tasks=("mountain-car",), seeds=3, executor=LocalExecutor(1), rows_path=rows)
    result = pipeline.run(**kwargs, job=_fake)
    s = result["summary"]["mountain-car"]
    assert s["learned"] == 2 and s["seeds"] == 3
    assert s["median_total_s"] == 20.0 and s["min_final"] == 0.0 and s["median_final"] == 0.1
    lines = rows.read_text().splitlines()
    rows.write_text("\n".join(lines[:2]) + "\n")  # interrupted after one row

    def only_the_missing(task, seed, *args):
        assert seed != 0, "a finished row was run again"
        return _fake(task, seed, *args)

    again = pipeline.run(**kwargs, job=only_the_missing)
    assert again["rows"] == result["rows"]
    assert "| mountain-car | 1 | NO |" in pipeline.format_table(again)
    with pytest.raises(ValueError, match="another bench run"):
        pipeline.run(**{**kwargs, "seeds": 3}, episodes=7, job=_fake)


def test_dm_control_runs_on_its_fixed_seeds():
    assert pipeline.seeds_of("dmc:cartpole-swingup", 8) == [0, 1, 2, 3, 50, 51, 52, 53]
    assert pipeline.seeds_of("cartpole-swingup", 3) == [0, 1, 2]


def test_a_settings_file_reaches_every_job(tmp_path):
    """Oracle: the file's one-iteration budget bounds phase 1, the other fields derived."""
    path = tmp_path / "s.toml"
    path.write_text("[kipla]\nmax_iterations = 1\n")
    row = pipeline.learn_one("mountain-car", 0, 1, 1, str(path))
    assert row["phase1_iterations"] == 1
    seen = []

    def job(task, seed, episodes, curve_episodes, settings_path):
        seen.append(settings_path)
        return _fake(task, seed, episodes, curve_episodes)

    rows = tmp_path / "rows.jsonl"
    kwargs = dict(tasks=("mountain-car",), seeds=2, executor=LocalExecutor(1), rows_path=rows)
    pipeline.run(**kwargs, settings_path=path, job=job)
    assert seen == [str(path), str(path)]
    with pytest.raises(ValueError, match="another bench run"):  # rows of other settings
        pipeline.run(**kwargs, job=job)
    with pytest.raises(FileNotFoundError, match="settings file"):
        pipeline.run(**kwargs, settings_path=tmp_path / "none.toml", job=job)


def test_the_learning_curves_show_each_seed_and_the_published_marks():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rompla.viz.plots import draw_learning_curves

    rows = [
        {
            "seed": s,
            "curve": [
                {"interaction_s": 5.0 + s, "success": 0.5},
                {"interaction_s": 9.0 + s, "success": 1.0},
            ],
        }
        for s in range(2)
    ]
    fig, ax = plt.subplots()
    draw_learning_curves(ax, rows, "success", pipeline.PUBLISHED["cartpole-swingup"])
    seeds = [line for line in ax.lines if line.get_label().startswith("seed")]
    assert [list(line.get_xdata()) for line in seeds] == [[5.0, 9.0], [6.0, 10.0]]
    assert [list(line.get_ydata()) for line in seeds] == [[0.5, 1.0], [0.5, 1.0]]
    # a published learner is a mark above full success over its range of seconds
    marks = {c.get_label(): c for c in ax.containers}
    drops = marks["Black-DROPS (published)"]
    assert list(drops.lines[0].get_xdata()) == [18.0] and drops.lines[0].get_ydata()[0] > 1.0
    bar = drops.lines[2][0].get_segments()[0]
    assert bar[:, 0].tolist() == [16.0, 20.0]
    assert list(marks["PILCO (published)"].lines[0].get_xdata()) == [17.5]
    plt.close(fig)
