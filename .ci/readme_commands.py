"""Print one of the two commands of README.md's first screen, exactly as written there.

    python3 .ci/readme_commands.py main    # the install-and-run of the main job
    python3 .ci/readme_commands.py tests   # the install-and-test command

The README's first fenced ``bash`` block holds both, each on the line after its comment
(``# install and run the main job ...`` and ``# run the tests ...``). CI runs what this prints,
so the README and CI cannot drift apart. Standard library only (runs before any install).
"""

import sys
from pathlib import Path

MARKERS = {"main": "# install and run the main job", "tests": "# run the tests"}


def first_bash_block(text: str) -> list[str]:
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip() == "```bash")
    end = next(i for i in range(start + 1, len(lines)) if lines[i].strip() == "```")
    return lines[start + 1 : end]


def command(which: str, readme: Path) -> str:
    block = first_bash_block(readme.read_text())
    for i, line in enumerate(block[:-1]):
        if line.strip().startswith(MARKERS[which]):
            return block[i + 1].strip()
    raise SystemExit(f"README.md: no line after {MARKERS[which]!r} in the first bash block")


if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1] not in MARKERS:
        raise SystemExit(f"usage: {sys.argv[0]} {{{'|'.join(MARKERS)}}}")
    print(command(sys.argv[1], Path(__file__).resolve().parent.parent / "README.md"))
