"""Where the repository is, for the defaults that live in it (results/, the agent's parameter
files under src/). Found from this file: the source tree (src/kac_tools/kac_tools/) and the
workspace install (ros2_ws/install/kac_tools/lib/python3.X/site-packages/kac_tools/) both lie
inside it."""
from __future__ import annotations

from pathlib import Path


def project_root() -> Path:
    """The first parent of this file holding ``src/kac_tools/package.xml`` and ``scripts/``
    (``ros2_ws/`` holds ``src/`` too, as a link, but no ``scripts/``); else the current
    directory."""
    for parent in Path(__file__).resolve().parents:
        if (parent / "src" / "kac_tools" / "package.xml").is_file() and (parent / "scripts").is_dir():
            return parent
    return Path.cwd()


ROOT = project_root()
