"""The package's modules by size, largest first: a report to read, not a limit.

Usage: python scripts/module_sizes.py [--top N]

Each line gives a module's lines (all of them, blank and docstrings included), its share of the
package and its path. A long module is a question (does it hold more than one job?), not an
error: a feature kept whole in one module is better than one spread over several to fit a cap.
tests/test_structure.py only refuses a module over HARD_LIMIT lines.
"""

from __future__ import annotations

import argparse
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "mapgpt_cli"


def module_sizes(package_dir: Path = PACKAGE_DIR) -> list[tuple[int, Path]]:
    """(lines, path relative to the package's parent) of every module, largest first, then by path."""
    sizes = [
        (len(path.read_text(encoding="utf-8").splitlines()), path.relative_to(package_dir.parent))
        for path in package_dir.rglob("*.py")
    ]
    return sorted(sizes, key=lambda item: (-item[0], str(item[1])))


def report(sizes: list[tuple[int, Path]], top: int | None = None) -> str:
    """The report's text: one line per module, then the total."""
    total = sum(lines for lines, _ in sizes) or 1
    shown = sizes if top is None else sizes[:top]
    lines = [f"{n:6d}  {100 * n / total:5.1f}%  {path.as_posix()}" for n, path in shown]
    lines.append(f"{sum(n for n, _ in sizes):6d}  100.0%  {len(sizes)} modules")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=None, help="show only the N largest modules")
    args = parser.parse_args()
    print(report(module_sizes(), args.top))


if __name__ == "__main__":
    main()
