"""The README's Python examples run as written and print what the README says they print."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text(encoding="utf-8")
# a python block, then either "prints" and a fenced block (the whole output) or
# "prints `LINE` first" (the first line of the output)
EXAMPLE = re.compile(r"```python\n(?P<code>.*?)```\n+(?:prints\n+```\n(?P<out>.*?)```"
                     r"|prints `(?P<first>[^`]+)` first)", re.S)
EXAMPLES = list(EXAMPLE.finditer(README))


def test_the_readme_states_the_output_of_every_example():
    assert len(EXAMPLES) == README.count("```python") >= 2


@pytest.mark.slow
@pytest.mark.parametrize("i", range(len(EXAMPLES)))
def test_readme_example_prints_what_the_readme_says(i, tmp_path):
    m = EXAMPLES[i]
    r = subprocess.run([sys.executable, "-c", m["code"]], capture_output=True, text=True,
                       cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    if m["out"] is not None:
        assert r.stdout == m["out"]
    else:
        assert r.stdout.splitlines()[0] == m["first"]
