"""The documentation's claims that code can check: the tutorial learns what it says on the
files it ships, the API page covers ``rompla.__all__``, and the reference's tables have a
description for every field."""

import importlib.util
import json
import re
import shlex
import shutil
import sys
from pathlib import Path

import numba
import pytest

import rompla
from rompla.cli import main

DOCS = Path(__file__).resolve().parent.parent / "docs"
TUTORIAL = DOCS / "tutorial"


@pytest.fixture
def one_thread():
    """GAL-MPC on one of numba's threads: the same actions as on all of them, and no waiting
    for threads that other processes keep off the cores."""
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


def _commands() -> list[list[str]]:
    """The tutorial's commands, as its page shows them (``commands.sh``)."""
    lines = (TUTORIAL / "commands.sh").read_text().splitlines()
    return [shlex.split(line) for line in lines if line.startswith("rompla ")]


def test_tutorial_commands_learn_the_robot(tmp_path, monkeypatch, capsys, one_thread):
    for name in ("robot.xml", "task.toml"):
        shutil.copy(TUTORIAL / name, tmp_path)
    monkeypatch.chdir(tmp_path)
    commands = _commands()
    assert [command[1] for command in commands] == ["learn", "eval", "plot"]
    for command in commands:
        assert main(command[1:]) == 0, command
    run = tmp_path / "runs" / "robot"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["verdict"] == "solved"
    rate = re.search(r"^success_rate\s+(\S+)$", capsys.readouterr().out, re.MULTILINE)
    assert float(rate[1]) >= 0.8  # the controller holds the pendulum up under the noise
    assert (run / "states.png").is_file() and (run / "phase1_errors.png").is_file()


def test_tutorial_python_learns_the_robot(tmp_path, one_thread):
    spec = importlib.util.spec_from_file_location("learn_robot", TUTORIAL / "learn_robot.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    result = module.main(out_dir=tmp_path / "robot")  # it checks the Python task is the file's
    assert result["summary"]["verdict"] == "solved"
    assert result["score"]["success_rate"] >= 0.8
    assert (tmp_path / "robot" / "controller").is_dir()


def _documented() -> list[str]:
    """The names ``docs/api.md`` documents, from its autodoc (and ``py:data``) directives."""
    text = (DOCS / "api.md").read_text()
    pattern = r"^\.\. (?:auto(?:class|function|data)|py:data):: rompla\.(\w+)\s*$"
    return re.findall(pattern, text, flags=re.MULTILINE)


def test_api_page_documents_every_public_name_once():
    documented = _documented()
    assert sorted(documented) == sorted(set(documented)), "a name documented twice"
    assert set(documented) == set(rompla.__all__)


@pytest.fixture
def fields_extension():
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        yield importlib.import_module("rompla_fields")
    finally:
        sys.path.remove(str(DOCS / "_ext"))


def test_reference_tables_describe_every_field(fields_extension):
    pages = [DOCS / "reference" / "settings.md", DOCS / "reference" / "task-file.md"]
    directives = re.findall(
        r"^```\{fields\} (\S+)\n((?::.*\n)*)", "".join(p.read_text() for p in pages), re.M
    )
    assert len(directives) >= 10
    for path, options in directives:
        cls = fields_extension.import_object(path)
        described = fields_extension.field_descriptions(cls)
        excluded = re.search(r"^:exclude: (.*)$", options, re.M)
        excluded = {n.strip() for n in excluded[1].split(",")} if excluded else set()
        names = {name for name, _, _ in fields_extension.field_rows(cls)} - excluded
        assert names <= {n for n, text in described.items() if text}, path
