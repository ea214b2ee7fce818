"""The figures the README and the benchmark pages show are the committed results'."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("render_results", ROOT / "docs/render_results.py")
render_results = importlib.util.module_from_spec(spec)
spec.loader.exec_module(render_results)


def test_every_page_shows_the_committed_results():
    assert render_results.stale() == [], "run: python docs/render_results.py"


@pytest.mark.parametrize("name", render_results.names())
def test_each_result_says_what_made_it_and_is_shown(name):
    result = json.loads((ROOT / "docs/results" / f"{name}.json").read_text())
    made = result["provenance"]
    assert made["command"].startswith("rompla bench ") and made["date"][:4].isdigit()
    assert made["commit"] is None or len(made["commit"]) >= 7
    shown = "".join(p.read_text() for p in render_results.PAGES)
    assert f"<!-- results: {name} -->" in shown  # a result nobody shows is a stale file


def test_the_summary_is_computed_from_the_results():
    summary = render_results.summary()
    for name in render_results.names():
        result = render_results.load(name)
        command = render_results.shown(result["provenance"]["command"])
        if result["provenance"]["command"].split()[2] not in render_results.WHOLE:
            assert command not in summary  # a component bench: on its own page only
            continue
        if "learned_and_robust" in result:
            assert f"{result['learned']} solved, {result['learned_and_robust']} of" in summary
            continue
        for s in result["summary"].values():
            assert f"{s['learned']}/{s['seeds']} solved" in summary
            assert f"median {s['median_total_s']:.1f} s of interaction" in summary


def test_a_block_that_differs_from_its_result_is_re_rendered():
    name = render_results.names()[0]
    page = f"intro\n<!-- results: {name} -->\n| a figure typed by hand |\n<!-- /results -->\nend\n"
    out = render_results.rendered(page)
    assert out != page and "typed by hand" not in out
    assert out.startswith("intro\n") and out.endswith("<!-- /results -->\nend\n")
    assert render_results.rendered(out) == out
    with pytest.raises(FileNotFoundError, match="no result file"):
        render_results.rendered("<!-- results: nope -->\n<!-- /results -->")
