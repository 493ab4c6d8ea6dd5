"""The README's set-up commands and its Python example run exactly as written."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README.read_text(), flags=re.S)


def test_setup_commands_come_first():
    first = _blocks("bash")[0].splitlines()
    assert first[0].startswith("pip install . && shapeatlas demo --out demo-output")
    assert first[1].startswith("bash .ci/run")
    assert README.read_text().index("```bash") < README.read_text().index("```python")


def test_python_example_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the examples write files where they run
    blocks = _blocks("python")
    assert blocks
    for code in blocks:
        exec(compile(code, str(README), "exec"), {"__name__": "readme"})


def test_rust_example_is_the_quickstart_program():
    rust = _blocks("rust")
    assert len(rust) == 1
    example = (README.parent / "rust/shapeatlas/examples/quickstart.rs").read_text()
    body = example[example.index("use shapeatlas") :]
    assert rust[0].strip() == body.strip()
