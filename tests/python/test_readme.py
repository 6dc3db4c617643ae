"""The README and docs/ stay true: the README's Python example runs and prints
what it says, docs/variables.md is the page generated from
buildscripts/variables.py, and every relative link of the README and of the
docs pages resolves, with every docs page reachable from an index."""

import os
import re
import subprocess
import sys

import pytest

from fmus import DIST, FMU2, REPO, SPECIMEN, require

README = REPO / "README.md"
DOCS = REPO / "docs"
VARIABLES_DOC = DOCS / "variables.md"
sys.path.insert(0, str(REPO / "buildscripts"))

# [text](target) and ![alt](target); a target ends at whitespace or ")".
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def test_variables_doc_is_current():
    import generate

    from aclfiber.specimen import load_specimen

    generate.select_model("acl")
    page = generate.variables_doc(load_specimen(SPECIMEN), SPECIMEN, VARIABLES_DOC)
    assert VARIABLES_DOC.read_text(encoding="utf-8") == page, (
        "docs/variables.md is stale: run python buildscripts/generate.py "
        "--specimen data/specimens/human_lenhart2015 --variables-doc docs/variables.md"
    )


def test_python_example_runs(tmp_path):
    require(FMU2)
    # The example opens "dist/ACLFiber_fmi2.fmu": run it where dist/ is the FMUs' folder.
    (tmp_path / "dist").symlink_to(DIST.resolve(), target_is_directory=True)
    code = re.search(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S).group(1)
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    first = out.stdout.splitlines()[0]
    assert first == "0 deg: ACL force on the tibia [-3.73  5.4   1.87] N", out.stdout


def test_own_specimen_tutorial_runs(tmp_path):
    """docs/own-specimen.md's block writes a specimen and a trajectory that
    both readers' Python side loads, and prints what the page says."""
    page = (DOCS / "own-specimen.md").read_text(encoding="utf-8")
    code = re.search(r"```python\n(.*?)```", page, re.S).group(1)
    env = {**os.environ, "PYTHONPATH": str(REPO / "python")}
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    assert out.stdout.strip() == "4 fibers, 31 poses", out.stdout
    assert (tmp_path / "my_knee" / "specimen.txt").is_file()


def test_other_tools_fmpy_block_runs():
    """docs/other-tools.md's fmpy block (run where it says: the repository)
    prints the peak it states."""
    require(FMU2)
    page = (DOCS / "other-tools.md").read_text(encoding="utf-8")
    code = re.search(r"```python\n(.*?)```", page, re.S).group(1)
    env = {**os.environ, "PYTHONPATH": str(REPO / "python")}
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, env=env, check=True
    )
    assert out.stdout.strip() == "peak ACL force 157.2 N", out.stdout


def _pages():
    return [README] + sorted(DOCS.glob("*.md"))


def _without_code_blocks(text):
    return re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)


def _without_code(text):
    """The markdown outside fenced code blocks and inline code spans."""
    return re.sub(r"`[^`\n]*`", "", _without_code_blocks(text))


def _links(page):
    """The relative link targets of page: (file, anchor or None)."""
    for target in LINK.findall(_without_code(page.read_text(encoding="utf-8"))):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto: ...
            continue
        path, _, anchor = target.partition("#")
        yield (page.parent / path).resolve() if path else page, anchor or None


def _anchors(page):
    """GitHub's anchors of page's headings: lower case, punctuation dropped,
    spaces as hyphens."""
    heads = re.findall(r"^#+ (.*)$", _without_code_blocks(page.read_text(encoding="utf-8")), re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


@pytest.mark.parametrize("page", _pages(), ids=lambda p: p.relative_to(REPO).as_posix())
def test_relative_links_resolve(page):
    broken = []
    for target, anchor in _links(page):
        if not target.exists():
            broken.append(f"{target}: no such file")
        elif anchor and target.suffix == ".md" and anchor not in _anchors(target):
            broken.append(f"{target}#{anchor}: no such heading")
    assert not broken, f"{page.relative_to(REPO)}: " + "; ".join(broken)


def test_every_docs_page_is_reachable():
    indexes = [README, DOCS / "README.md"]
    linked = {target for index in indexes for target, _ in _links(index)}
    unreachable = [
        p.name for p in DOCS.glob("*.md") if p not in indexes and p.resolve() not in linked
    ]
    assert not unreachable, (
        "docs pages linked from neither README.md nor docs/README.md: "
        + ", ".join(sorted(unreachable))
    )
