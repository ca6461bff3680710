"""Every relative link in README.md and docs/*.md points to a file of the repository, and every
`#anchor` to a heading of its target (GitHub's anchor rule), so the README's map of the docs
stays true when a page moves or a heading is renamed."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
LINK = re.compile(r"\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def _pages() -> list[Path]:
    return [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = heading.strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    return {anchor(m.group(1)) for m in re.finditer(r"^#+\s+(.*)$", text, re.M)}


def test_anchor_rule() -> None:
    assert anchor("7. Results (in-process, default configuration, no retuning across cases)") \
        == "7-results-in-process-default-configuration-no-retuning-across-cases"
    assert anchor("Bus budget") == "bus-budget"
    assert anchor("Emulator: `etwrv-emulator` (= `python -m plant_emulator`)") \
        == "emulator-etwrv-emulator--python--m-plant_emulator"


def test_relative_links_resolve() -> None:
    broken: list[str] = []
    for page in _pages():
        text = FENCE.sub("", page.read_text(encoding="utf-8"))
        for target in LINK.findall(text):
            if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
                continue
            path_part, _, frag = target.partition("#")
            dest = (page.parent / path_part).resolve() if path_part else page
            if not dest.exists():
                broken.append(f"{page.relative_to(REPO)}: {target} (no such file)")
            elif frag and dest.suffix == ".md" and frag not in _anchors(dest):
                broken.append(f"{page.relative_to(REPO)}: {target} (no such heading)")
    assert broken == []


def test_readme_test_command_is_what_ci_runs() -> None:
    """The README's test command and `.ci/run`'s tier 1 are the same command, word for word."""
    command = "python -m pytest -q"
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    quick_start = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    assert re.search(rf"^{re.escape(command)}\s+#", quick_start, re.M), "README quick start"
    ci = (REPO / ".ci" / "run").read_text(encoding="utf-8")
    tier1 = [line for line in ci.splitlines() if line.startswith('run_tier "tier 1')]
    assert len(tier1) == 1 and tier1[0].endswith(f'" {command}'), tier1
