"""Render the committed bench results into the README and the benchmark pages.

Every figure the README and ``docs/benchmarks/`` show comes from a file in ``docs/results/``: a
bench's ``--json`` output with its ``provenance`` (the command, the commit, the date).  A page
marks where a result goes with ``<!-- results: NAME -->`` ... ``<!-- /results -->``; NAME is a
result file's stem (its full table) or ``summary`` (one line per result file).

Usage::

    python docs/render_results.py import BENCH.json NAME [--command CMD --commit SHA]
    python docs/render_results.py            # rewrite the marked blocks
    python docs/render_results.py --check    # exit 1 if a block differs from its results
    python docs/render_results.py figures    # redraw the learning curves from their results
"""

from __future__ import annotations

import argparse
import importlib
import json
import re
import sys
from pathlib import Path
from types import ModuleType

from rompla.bench import generality, systems

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs" / "benchmarks").glob("*.md"))]
BLOCK = re.compile(r"(<!-- results: ([\w.-]+) -->\n)(.*?)(<!-- /results -->)", re.S)


def load(name: str) -> dict:
    path = RESULTS / f"{name}.json"
    if not path.is_file():
        raise FileNotFoundError(f"no result file {path} (names: {', '.join(names())})")
    return json.loads(path.read_text())


def names() -> list[str]:
    return sorted(p.stem for p in RESULTS.glob("*.json"))


def made_by(result: dict) -> str:
    """One line: the command, the commit and the date that produced ``result``."""
    p = result["provenance"]
    commit = "an unknown commit" if p["commit"] is None else f"commit {short_commit(p)}"
    return f"Made by `{shown(p['command'])}` at {commit}, {p['date'][:10]}."


def short_commit(provenance: dict) -> str:
    """The commit's first seven digits, marked when the tree had uncommitted changes (the
    page that shows the result says which)."""
    if provenance["commit"] is None:
        return "?"
    dirty = " (uncommitted changes)" if provenance.get("dirty") else ""
    return provenance["commit"][:7] + dirty


def shown(command: str) -> str:
    """``command`` without the options that only say where its files went or how many
    processes ran it."""
    words, kept = command.split(), []
    while words:
        word = words.pop(0)
        if word in HIDDEN:
            words.pop(0)
        else:
            kept.append(word)
    return " ".join(kept)


HIDDEN = {"--rows", "--json", "--png", "--workers"}


def table(name: str) -> str:
    """A result file's full table, as its bench prints it, and where it came from."""
    result = load(name)
    text = bench_of(result).format_table(result)
    if not any(line.startswith("|") for line in text.splitlines()):  # a bench's plain text
        return f"```text\n{text}\n```\n\n{made_by(result)}\n"
    return f"{spaced(text)}\n\n{made_by(result)}\n"


def bench_of(result: dict) -> ModuleType:
    """The bench module that made ``result``, by its command (``rompla bench WHAT ...``)."""
    what = result["provenance"]["command"].split()[2]
    return importlib.import_module(f"rompla.bench.{what.replace('-', '_')}")


def spaced(text: str) -> str:
    """``text`` with a blank line wherever a table starts or ends, as Markdown wants."""
    out: list[str] = []
    for line in text.splitlines():
        if out and out[-1] and out[-1].startswith("|") != line.startswith("|"):
            out.append("")
        out.append(line)
    return "\n".join(out)


def summary_line(name: str) -> str:
    result = load(name)
    commit = short_commit(result["provenance"])
    return "\n".join(f"{line} {commit} |" for line in _summary(result).splitlines())


def _summary(result: dict) -> str:
    command = f"`{shown(result['provenance']['command'])}`"
    if bench_of(result) in (generality, systems):
        m = result["median"]
        family = (
            "cart-poles and pendulums" if bench_of(result) is generality else "two-link systems"
        )
        return (
            f"| {command} | {result['systems']} drawn {family}, bench seed "
            f"{result['seed']} | {result['learned']} solved, {result['learned_and_robust']} of "
            f"them ≥ {100 * generality.ROBUST:.0f} % at 10 % noise; medians {m['phase1_s']:.1f} s "
            f"+ {m['phase2_s']:.1f} s of interaction |"
        )
    lines = []
    for task, s in result["summary"].items():
        rows = [r for r in result["rows"] if r["task"] == task]
        worst = max(r["total_s"] for r in rows)
        if s["metric"] == "suite_return":
            final = (
                f"suite return median {s['median_final']:.0f}, worst {s['min_final']:.0f}; "
                f"median {s['median_env_steps']:.0f} environment steps"
            )
        else:
            noise = rows[0]["final"]["noise"]
            final = f"worst controller {100 * s['min_final']:.0f} % at noise {noise:g}"
        lines.append(
            f"| {command} | {task}, {s['seeds']} seeds | {s['learned']}/{s['seeds']} solved; "
            f"median {s['median_total_s']:.1f} s of interaction (worst {worst:.1f} s); {final} |"
        )
    return "\n".join(lines)


def summary() -> str:
    """One line per result of the benches that learn whole tasks (the component benches'
    figures are on their own page)."""
    head = "| command | what | result | commit |\n| --- | --- | --- | --- |\n"
    whole = [n for n in names() if bench_of(load(n)).__name__.rsplit(".", 1)[1] in WHOLE]
    return head + "\n".join(summary_line(n) for n in whole) + "\n"


WHOLE = {"pipeline", "generality", "systems"}


def render(name: str) -> str:
    return summary() if name == "summary" else table(name)


def rendered(text: str) -> str:
    """``text`` with every marked block replaced by its rendering."""
    return BLOCK.sub(lambda m: m[1] + render(m[2]) + m[4], text)


def stale() -> list[Path]:
    """The pages whose marked blocks differ from the committed results."""
    return [p for p in PAGES if p.is_file() and rendered(p.read_text()) != p.read_text()]


def import_result(source: Path, name: str, command: str | None, commit: str | None) -> Path:
    """Copy a bench's JSON into ``docs/results/NAME.json``, with its provenance (given ones
    for a result written before benches recorded their own)."""
    result = json.loads(Path(source).read_text())
    if "provenance" not in result:
        if command is None or commit is None:
            raise ValueError(f"{source} has no provenance: pass --command and --commit")
        date = input_date(source)
        result["provenance"] = {"command": command, "commit": commit, "date": date}
    target = RESULTS / f"{name}.json"
    RESULTS.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(result, indent=1) + "\n")
    return target


def input_date(source: Path) -> str:
    from datetime import datetime, timezone

    stamp = datetime.fromtimestamp(Path(source).stat().st_mtime, timezone.utc)
    return stamp.isoformat(timespec="seconds")


FIGURES = {  # a learning-curve figure of docs/figures/ and the result it is drawn from
    "pipeline_cartpole": "cartpole-pipeline",
    "pipeline_dmc": "dmc-cartpole-pipeline",
    "pipeline_mountain_car": "mountain-car-pipeline",
}


def draw_figures() -> list[Path]:
    from rompla.bench.pipeline import PUBLISHED
    from rompla.viz.plots import plot_learning_curves

    paths = []
    for figure, name in FIGURES.items():
        paths.append(ROOT / "docs" / "figures" / f"{figure}.png")
        plot_learning_curves(load(name), paths[-1], published=PUBLISHED)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report stale pages")
    sub = parser.add_subparsers(dest="command")
    imp = sub.add_parser("import", help="add a bench result to docs/results/")
    imp.add_argument("source", type=Path)
    imp.add_argument("name")
    imp.add_argument("--command", dest="made_with")
    imp.add_argument("--commit")
    sub.add_parser("figures", help="redraw the learning curves from docs/results/")
    args = parser.parse_args(argv)
    if args.command == "figures":
        for path in draw_figures():
            print(f"drew {path.relative_to(ROOT)}")
        return 0
    if args.command == "import":
        print(f"wrote {import_result(args.source, args.name, args.made_with, args.commit)}")
        return 0
    old = stale()
    if args.check:
        for page in old:
            print(f"{page.relative_to(ROOT)} differs from docs/results/", file=sys.stderr)
        return 1 if old else 0
    for page in old:
        page.write_text(rendered(page.read_text()))
        print(f"rendered {page.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
