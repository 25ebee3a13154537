"""Every runnable block of README.md and of the user guide runs and prints what the page shows.

Runnable blocks:

- a ```` ```console ```` block: each ``$ torchskin …`` line runs (as ``python -m torchskin.cli …``,
  in an empty scratch folder: the default configs come from the package); the lines up to the next ``$``
  are its standard output;
- a ```` ```python ```` block followed by a ```` ```text ```` block: the code runs in a fresh
  interpreter, and the text block is its standard output.

Both run with ``OMP_NUM_THREADS=1`` and ``TORCHSKIN_DATA`` as the other tests find it. An HTML
comment on the line before a block says more: ``<!-- test: skip -->`` (not run: installation
commands), ``<!-- test: slow -->``, ``<!-- test: needs curet/abrdf.dat -->`` (skipped, naming the
file and the data guide, where the data are missing), ``<!-- test: timing seconds -->`` (the
column ``seconds`` of a printed Markdown table holds timings). Tags combine with commas.

Tolerances: a number followed by `` s``, or in a timing column, is a timing, which depends on the
machine: it passes within a factor of 10 of the page's value. Every other number must match to ±1 in its last
printed digit; the words must match exactly (runs of spaces count as one).

Refresh the outputs shown, after a change that moves them::

    python tests/test_readme.py --update            # README.md and docs/guide/*.md
    python tests/test_readme.py --update README.md
"""
from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", *sorted((REPO / "docs" / "guide").glob("*.md"))]
FENCE = re.compile(r"^(<!-- test: (?P<tags>[^>]*) -->\n)?```(?P<lang>[a-z]*)\n(?P<body>.*?)^```\n", re.M | re.S)
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:e[-+]?\d+)?", re.I)
TIMING = re.compile(r"^\s*s\b")
TIMING_FACTOR = 10.0


@dataclass
class Block:
    page: Path
    line: int
    kind: str            # "console" or "python"
    code: str            # python source, or the console block's text
    expected: str        # the output shown (python); unused for console (inside ``code``)
    span: tuple[int, int]  # characters of the output to replace on --update
    tags: tuple[str, ...]

    @property
    def id(self) -> str:
        return f"{self.page.name}:{self.line}"


def blocks(page: Path) -> list[Block]:
    """The runnable blocks of ``page``, in order."""
    text = page.read_text(encoding="utf-8")
    found, fences = [], list(FENCE.finditer(text))
    for i, m in enumerate(fences):
        tags = tuple(t.strip() for t in (m.group("tags") or "").split(",") if t.strip())
        if "skip" in tags:
            continue
        line = text.count("\n", 0, m.start("body"))
        if m.group("lang") == "console" and "\n$ torchskin" in "\n" + m.group("body"):
            found.append(Block(page, line, "console", m.group("body"), "", m.span("body"), tags))
        elif m.group("lang") == "python" and i + 1 < len(fences):
            nxt = fences[i + 1]
            if nxt.group("lang") == "text" and text[m.end():nxt.start()].strip() == "":
                found.append(Block(page, line, "python", m.group("body"), nxt.group("body"), nxt.span("body"), tags))
    return found


def _environment() -> dict[str, str]:
    sys.path.insert(0, str(REPO / "tests"))
    from conftest import data_root

    path = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    env = dict(os.environ, PYTHONPATH=path, OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    if data_root() is not None:
        env["TORCHSKIN_DATA"] = str(data_root())
    return env


def _run(args: list[str], cwd: Path, env: dict[str, str], stdin: str | None = None) -> str:
    done = subprocess.run(args, cwd=cwd, env=env, input=stdin, capture_output=True, text=True, timeout=900)
    if done.returncode != 0:
        raise AssertionError(f"{shlex.join(args)} exited {done.returncode}:\n{done.stdout}\n{done.stderr}")
    return done.stdout


def run_block(block: Block) -> str:
    """The block's output as it is now: python's stdout, or the console text with fresh outputs."""
    env = _environment()
    with tempfile.TemporaryDirectory() as scratch:
        cwd = Path(scratch)
        if block.kind == "python":
            return _run([sys.executable, "-"], cwd, env, stdin=block.code)
        lines = []
        for line in block.code.splitlines():
            if line.startswith("$ "):
                lines.append(line)
                words = shlex.split(line[2:].split("  #")[0])
                if words[0] != "torchskin":
                    raise ValueError(f"{block.id}: only '$ torchskin …' lines run, got {line!r}")
                lines += _run([sys.executable, "-m", "torchskin.cli", *words[1:]], cwd, env).rstrip("\n").splitlines()
        return "\n".join(lines) + "\n"


def _numbers_match(shown: str, got: str, timing: bool) -> bool:
    a, b = float(shown), float(got)
    if timing:
        return a > 0 and b > 0 and 1 / TIMING_FACTOR <= b / a <= TIMING_FACTOR
    decimals = shown.lower().split("e")[0]
    digits = len(decimals.split(".")[1]) if "." in decimals else 0
    exponent = int(shown.lower().split("e")[1]) if "e" in shown.lower() else 0
    return abs(a - b) <= 1.0001 * 10.0 ** (exponent - digits)


def _timing_columns(text: str, columns: set[str]) -> str:
    """``text`` with a `` s`` after every value in the named columns of its Markdown tables."""
    out, marked = [], []
    for line in text.splitlines():
        cells = line.split("|")
        if not line.startswith("|"):
            marked = []
        elif not marked:
            marked = [i for i, c in enumerate(cells) if c.strip() in columns]
        elif not set(line) <= set("|-: "):
            line = "|".join(f"{c.rstrip()} s " if i in marked and c.strip() else c for i, c in enumerate(cells))
        out.append(line)
    return "\n".join(out)


def differences(shown: str, got: str, timing_columns: set[str] = frozenset()) -> list[str]:
    """Lines where ``got`` differs from ``shown`` beyond the stated tolerances (empty: they agree)."""
    problems = []
    if timing_columns:
        shown, got = _timing_columns(shown, timing_columns), _timing_columns(got, timing_columns)
    shown_lines, got_lines = shown.strip("\n").splitlines(), got.strip("\n").splitlines()
    if len(shown_lines) != len(got_lines):
        return [f"{len(shown_lines)} lines shown, {len(got_lines)} printed:\n{got}"]
    for s, g in zip(shown_lines, got_lines):
        s_words, g_words = NUMBER.split(" ".join(s.split())), NUMBER.split(" ".join(g.split()))
        s_nums, g_nums = NUMBER.findall(" ".join(s.split())), NUMBER.findall(" ".join(g.split()))
        ok = s_words == g_words and len(s_nums) == len(g_nums)
        ok = ok and all(_numbers_match(a, b, bool(TIMING.match(s_words[i + 1])))
                        for i, (a, b) in enumerate(zip(s_nums, g_nums)))
        if not ok:
            problems.append(f"shown:   {s}\nprinted: {g}")
    return problems


def _timing_tags(block: Block) -> set[str]:
    return {tag[len("timing "):].strip() for tag in block.tags if tag.startswith("timing ")}


def _require(block: Block) -> None:
    for tag in block.tags:
        if tag.startswith("needs "):
            from conftest import require_data

            require_data(*tag[len("needs "):].split("/"))


def _params():
    for page in PAGES:
        for block in blocks(page):
            marks = [pytest.mark.slow] if "slow" in block.tags or page.parent.name == "guide" else []
            yield pytest.param(block, id=block.id, marks=marks)


@pytest.mark.parametrize("block", list(_params()))
def test_block_prints_what_the_page_shows(block):
    _require(block)
    got = run_block(block)
    shown = block.code if block.kind == "console" else block.expected
    problems = differences(shown, got, _timing_tags(block))
    print(f"{block.id}: {len(shown.splitlines())} lines compared")
    assert not problems, f"{block.id} (refresh: python tests/test_readme.py --update {block.page.name}):\n" + \
        "\n".join(problems)


def test_differences_apply_the_tolerances():
    assert differences("took 10.0 s, Δ 0.368", "took 31.5 s, Δ 0.369") == []
    assert differences("took 10.0 s", "took 150.0 s") != []         # a timing beyond ×10
    assert differences("Δ 0.368", "Δ 0.370") != []                  # two in the last digit
    assert differences("1.2e-06", "1.3e-06") == [] and differences("1.2e-06", "1.4e-06") != []
    assert differences("status ok", "status failed") != []
    table = "| model | seconds |\n|---|---|\n| a | {} |"
    assert differences(table.format("1.0"), table.format("2.0"), {"seconds"}) == []
    assert differences(table.format("1.0"), table.format("2.0")) != []


def update(pages: list[Path], slow: bool = True) -> int:
    """Rewrite the outputs shown in ``pages`` from fresh runs (blocks whose data are missing are left)."""
    for page in pages:
        for block in reversed(blocks(page)):          # from the end: earlier spans stay valid
            if not slow and "slow" in block.tags:
                continue
            try:
                _require(block)
            except pytest.skip.Exception as exc:
                print(f"{block.id}: left as it is ({exc})")
                continue
            got = run_block(block)
            text = page.read_text(encoding="utf-8")
            start, end = block.span
            page.write_text(text[:start] + got + text[end:], encoding="utf-8")
            same = not differences(text[start:end], got, _timing_tags(block))
            print(f"{block.id}: {'unchanged' if same else 'updated'}")
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--update", nargs="*", metavar="PAGE", help="rewrite the outputs shown (default: every page)")
    parser.add_argument("--skip-slow", action="store_true", help="leave the blocks marked slow as they are")
    args = parser.parse_args()
    if args.update is None:
        parser.error("nothing to do: pass --update [PAGE ...]")
    sys.exit(update([Path(p).resolve() for p in args.update] or PAGES, slow=not args.skip_slow))
