"""Benchmark and reproduction tables on ``docs/results.md``, written by the scripts that measure them.

Each script ends with ``sys.exit(run_with_docs(main, "NAME"))``. Given ``--write-docs``, the
script runs as usual, its standard output is kept, and the region of ``docs/results.md`` between
``<!-- BEGIN NAME -->`` and ``<!-- END NAME -->`` is replaced (atomically: a temporary file
renamed over the page) by

- one line with the date, the machine, torch's version and thread count, and the command that
  regenerates the region;
- the Markdown the script printed: runs of table rows (``|``), list items (``- ``) and bold
  captions (``**…**``);
- the whole output, folded.

Refresh every region, each by the command recorded in it (slow: it reruns every benchmark)::

    python experiments/results_docs.py --run            # all regions
    python experiments/results_docs.py --run bench_align bench_layer
    python experiments/results_docs.py                  # list the regions and their commands
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import io
import os
import platform
import re
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "docs" / "results.md"
FLAG = "--write-docs"
COMMAND_LINE = re.compile(r"Regenerate: `([^`]+)`")


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"


def replace_region(text: str, name: str, body: str) -> str:
    """``text`` with the region ``name`` holding ``body``; a missing or doubled marker is refused.

    >>> replace_region("a\\n<!-- BEGIN t -->\\nold\\n<!-- END t -->\\nb\\n", "t", "new")
    'a\\n<!-- BEGIN t -->\\nnew\\n<!-- END t -->\\nb\\n'
    """
    begin, end = _markers(name)
    for marker in (begin, end):
        if text.count(marker) != 1:
            raise ValueError(f"region {name!r}: expected the marker {marker!r} once, found it {text.count(marker)} times")
    head, rest = text.split(begin)
    _, tail = rest.split(end)
    return f"{head}{begin}\n{body.strip()}\n{end}{tail}"


def write_region(name: str, body: str, path: Path = RESULTS) -> Path:
    """Replace region ``name`` of ``path`` by ``body``, atomically (a temporary file renamed over it)."""
    path = Path(path)
    text = replace_region(path.read_text(encoding="utf-8"), name, body)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def machine() -> str:
    """CPU model (where Linux names it), core count, OS."""
    model = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return f"{model}, {os.cpu_count()} CPU cores, {platform.system()} {platform.machine()}"


def _markdown(line: str) -> str | None:
    """The kind of Markdown a printed line is for the page (a table row, a list item or a bold
    caption), None for plain output."""
    if line.lstrip().startswith("|"):
        return "table"
    if line.startswith(("- ", "  - ")):
        return "list"
    return "caption" if line.startswith("**") and line.rstrip().endswith("**") else None


def region_body(output: str, command: str, threads: int, torch_version: str) -> str:
    """The region's text: a provenance line, the printed Markdown (tables, lists, bold captions),
    then the full output folded."""
    lines = output.rstrip().splitlines()
    tables, current, kind = [], [], None
    for line in lines + [""]:
        this = _markdown(line)
        if current and this != kind:
            tables.append("\n".join(current))
            current = []
        if this:
            current.append(line.rstrip() if line.startswith("  - ") else line.strip())
        kind = this
    date = datetime.date.today().isoformat()
    parts = [f"*Measured {date} on {machine()}; torch {torch_version}, {threads} thread(s). "
             f"Regenerate: `{command}`*", *tables,
             '??? note "Full output"\n\n    ```text\n' + "\n".join(f"    {l}" for l in lines) + "\n    ```"]
    return "\n\n".join(parts)


class _Tee(io.TextIOBase):
    def __init__(self, stream):
        self.stream, self.kept = stream, io.StringIO()

    def write(self, s):
        self.kept.write(s)
        return self.stream.write(s)

    def flush(self):
        self.stream.flush()


def run_with_docs(main, name: str, path: Path = RESULTS):
    """Run ``main()`` (which reads ``sys.argv``); with ``--write-docs``, write its output to region ``name``.

    The flag is taken out of ``sys.argv`` before ``main`` parses it. The region is written only
    when ``main`` succeeds (returns 0 or None). Returns what ``main`` returned.
    """
    write = FLAG in sys.argv
    sys.argv = [a for a in sys.argv if a != FLAG]
    if {"-h", "--help"} & set(sys.argv[1:]):
        try:
            return main()
        finally:
            print(f"\n  {FLAG}  also rewrite the region '{name}' of docs/results.md with this run's tables")
    tee = _Tee(sys.stdout)
    with contextlib.redirect_stdout(tee):
        status = main()
    if write and status in (0, None):
        import torch

        script = Path(sys.argv[0]).resolve()
        with contextlib.suppress(ValueError):
            script = script.relative_to(REPO)
        command = shlex.join(["python", str(script), *sys.argv[1:], FLAG])
        write_region(name, region_body(tee.kept.getvalue(), command, torch.get_num_threads(), torch.__version__), path)
        print(f"wrote the region '{name}' of {path}")
    return status


def regions(path: Path = RESULTS) -> dict[str, str | None]:
    """Every region of ``path`` and the command recorded in it (None where it records none)."""
    text = Path(path).read_text(encoding="utf-8")
    found = {}
    for match in re.finditer(r"<!-- BEGIN (\S+) -->(.*?)<!-- END \1 -->", text, flags=re.S):
        command = COMMAND_LINE.search(match.group(2))
        found[match.group(1)] = command.group(1) if command else None
    return found


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", nargs="*", metavar="NAME", help="rerun these regions' commands (none named: all)")
    args = parser.parse_args(argv)
    found = regions()
    if args.run is None:
        for name, command in found.items():
            print(f"{name:20s} {command or '(no command recorded)'}")
        return 0
    unknown = sorted(set(args.run) - set(found))
    if unknown:
        print(f"error: no region {', '.join(unknown)} in {RESULTS} (regions: {', '.join(found)})", file=sys.stderr)
        return 2
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    failed = []
    for name in args.run or list(found):
        if not found[name]:
            print(f"{name}: no command recorded, skipped", file=sys.stderr)
            continue
        print(f"== {name}: {found[name]}", flush=True)
        command = shlex.split(found[name])
        command[0] = sys.executable if command[0] == "python" else command[0]
        if subprocess.run(command, cwd=REPO, env=env).returncode != 0:
            failed.append(name)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
