"""README.md stays true: its Python example runs and prints what it says, and
its variable table is the one generated from buildscripts/variables.py."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
sys.path.insert(0, str(REPO / "buildscripts"))


def test_variable_table_is_current():
    import generate
    from aclfiber.specimen import load_specimen

    table = generate.markdown_table(generate.resolve(load_specimen(REPO / "data/specimens/human_lenhart2015")))
    text = README.read_text(encoding="utf-8")
    assert generate.readme_with_table(text, table) == text, \
        "README variable table is stale: run buildscripts/generate.py --readme README.md"


def test_python_example_runs():
    fmu = REPO / "dist" / "ACLFiber_fmi2.fmu"
    if not fmu.exists():
        pytest.skip("dist/ACLFiber_fmi2.fmu not built (make fmu)")
    code = re.search(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S).group(1)
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    first = out.stdout.splitlines()[0]
    assert first == "0 deg: ACL force on the tibia [-3.73  5.4   1.87] N", out.stdout
