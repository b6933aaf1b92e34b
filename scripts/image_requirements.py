"""The requirements the Docker image installs, one per line, from pyproject.toml alone (the Dockerfile's dependency
layer, issue 28 item 1): the build backend, the runtime `dependencies`, and every optional group except the ones
for developing the project and the env's desktop window (EXCLUDED_GROUPS), so an extra added later (a service,
recordings or Ray extra) lands in the image with no edit here.  A requirement naming the project itself (an
``all`` extra that lists the others as ``lanechange[serve,ray]``) is left out: its groups are listed already, and
pip would look the project up in the registry.  Duplicates are listed once, in first-seen order.

Standard library only, so the base image's python3 runs it before anything is installed:
``python3 scripts/image_requirements.py pyproject.toml > requirements.txt``.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path
from typing import Any

EXCLUDED_GROUPS = ("dev", "docs", "human")
"""Optional groups never in the image: development tools (tests, linters, the docs site) and the Gymnasium env's
desktop window (pygame), which a headless service has no screen for."""
NAME = re.compile(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)")
"""The distribution name at the start of a PEP 508 requirement."""


def normalized(name: str) -> str:
    """A distribution name as PEP 503 compares them (case and runs of -, _ and . ignored)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def image_requirements(pyproject: dict[str, Any]) -> list[str]:
    """The build system's requirements, the dependencies, then each optional group but EXCLUDED_GROUPS, in file
    order, without the project's own name and without repeats."""
    project = pyproject["project"]
    own = normalized(project["name"])
    listed = pyproject["build-system"]["requires"] + project.get("dependencies", [])
    for group, requirements in project.get("optional-dependencies", {}).items():
        if group not in EXCLUDED_GROUPS:
            listed += requirements
    out: list[str] = []
    for requirement in listed:
        name = NAME.match(requirement)
        if name is None:
            raise ValueError(f"pyproject.toml: {requirement!r} is not a requirement")
        if normalized(name.group(1)) != own and requirement not in out:
            out.append(requirement)
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: image_requirements.py PYPROJECT_TOML", file=sys.stderr)
        return 2
    print("\n".join(image_requirements(tomllib.loads(Path(argv[0]).read_text()))))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
