"""The user documentation's shape: a short README, the interface contract in docs/, links that
stay inside the repository and resolve, and product prose without development-log text.

Pure file checks (no package imports), so they run in milliseconds."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
DOCS = REPO / "docs"
README_MAX_LINES = 150


def doc_files() -> list[Path]:
    return [README, *sorted(DOCS.rglob("*.md"))]


def _rel(path: Path) -> str:
    return path.relative_to(REPO).as_posix()


# Inline links and images: [text](target "title") and ![alt](target). The target ends at the
# first space or closing parenthesis (no target in these docs contains either).
INLINE_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
# Reference definitions: [label]: target
REFERENCE_LINK = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s.*)?$", re.MULTILINE)
# Raw HTML links and images, should any page use them.
HTML_LINK = re.compile(r"<(?:a|img)\b[^>]*\b(?:href|src)\s*=\s*[\"']([^\"']+)[\"']", re.I)
URL_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
INLINE_CODE = re.compile(r"`[^`\n]*`")


def prose(text: str) -> str:
    """The text without fenced code blocks and inline code spans (where a literal such as a
    command line is not a link)."""
    return INLINE_CODE.sub("", FENCE.sub("", text))


def link_targets(text: str) -> list[str]:
    body = prose(text)
    return [m.group(1) for rx in (INLINE_LINK, REFERENCE_LINK, HTML_LINK)
            for m in rx.finditer(body)]


def link_problem(page: Path, target: str) -> str | None:
    """Why ``target`` (a link on ``page``) is not a relative link to a file or directory inside
    the repository, or None if it is one."""
    if URL_SCHEME.match(target) or target.startswith("//"):
        return "has a URL scheme (links must stay inside the repository)"
    if target.startswith("/"):
        return "is absolute (links must be relative)"
    path_part = target.split("#", 1)[0].split("?", 1)[0]
    if not path_part:
        return None   # an anchor on the same page
    resolved = (page.parent / path_part).resolve()
    if resolved != REPO and REPO not in resolved.parents:
        return "points outside the repository"
    if not resolved.exists():
        return "does not exist"
    return None


# Development-log text: references to the project's issue tracker, work sessions, the source
# papers by their file numbers instead of their titles.
DEV_LOG = {
    "an issue number": re.compile(r"\bissues?\s*#\s*\d+|(?<![\w&/#])#\d+\b", re.I),
    "a work session": re.compile(r"\bsessions?\b", re.I),
    "a source paper by number": re.compile(r"\bseeds?\s+0\d\d\b", re.I),
    "a particular machine": re.compile(r"\bthis (?:\d+-core )?VM\b", re.I),
}


def dev_log_hits(text: str) -> list[str]:
    hits = []
    for lineno, line in enumerate(text.splitlines(), 1):
        for what, rx in DEV_LOG.items():
            m = rx.search(line)
            if m:
                hits.append(f"line {lineno}: {what}: {m.group(0)!r}")
    return hits


# --- the checks themselves ---------------------------------------------------------------------

def test_readme_is_a_short_front_door():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines"


def test_interface_contract_page_exists():
    assert (DOCS / "interfaces.md").is_file()


def test_readme_links_into_docs():
    targets = link_targets(README.read_text(encoding="utf-8"))
    assert any(t.startswith("docs/") for t in targets)


@pytest.mark.parametrize("page", doc_files(), ids=_rel)
def test_every_link_is_relative_and_resolves_inside_the_repository(page: Path):
    text = page.read_text(encoding="utf-8")
    bad = [f"{t}: {why}" for t in link_targets(text) if (why := link_problem(page, t))]
    assert not bad, f"{_rel(page)}: " + "; ".join(bad)


@pytest.mark.parametrize("page", doc_files(), ids=_rel)
def test_documentation_has_no_development_log_text(page: Path):
    hits = dev_log_hits(page.read_text(encoding="utf-8"))
    assert not hits, f"{_rel(page)}: " + "; ".join(hits)


# --- the checkers catch what they are meant to, and nothing legitimate -------------------------

def test_link_checker_flags_broken_external_and_escaping_links():
    page = README
    assert link_problem(page, "docs/interfaces.md") is None
    assert link_problem(page, "docs/interfaces.md#time") is None
    assert link_problem(page, "#set-up") is None
    assert link_problem(page, "docs/no-such-page.md") == "does not exist"
    assert "URL scheme" in link_problem(page, "https://example.com/")
    assert "URL scheme" in link_problem(page, "mailto:someone@example.com")
    assert link_problem(page, "../shared/design/interfaces.md") == "points outside the repository"
    assert "absolute" in link_problem(page, "/etc/passwd")


def test_link_extraction_sees_links_and_images_but_not_code():
    text = ("See [the contract](docs/interfaces.md) and ![plot](docs/a.png \"title\").\n"
            "[ref]: docs/flight-stack.md\n"
            "`[not](a-link.md)`\n```\n[nor](this.md)\n```\n")
    assert link_targets(text) == ["docs/interfaces.md", "docs/a.png", "docs/flight-stack.md"]


def test_development_log_patterns_catch_log_text():
    for line in ("fixed in issue #11", "see #19", "the earlier session's code",
                 "as seed 000 does", "Seeds 001 and 002", "measured on this 2-core VM"):
        assert dev_log_hits(line), line


def test_development_log_patterns_leave_product_text_alone():
    for line in ("`--seed 1` sets the sensor noise", "mission_files/seed001_square.plan",
                 "gcs_scripts/experiments/seed000.py", "`--only seed002`",
                 "random seed 7", "colour #ff0000", "C# code", "a1#2", "the #anchor",
                 "seed 1 flies", "seeded streams", "this host's speed line", "MISSION_ITEM 0"):
        assert not dev_log_hits(line), line
