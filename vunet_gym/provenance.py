"""Where a result came from: the code's digest and commit and the weights' digests, for model
cards and result caches (no torch here)."""

from __future__ import annotations

import functools
import hashlib
import subprocess
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
WEIGHTS_DIR = _PACKAGE / "weights"
"""The shipped weights: ``<stem>.safetensors`` with a JSON card beside each."""


@functools.cache
def source_digest(shielded: bool = True) -> str:
    """First 12 hex digits of the SHA-256 over the Python sources a closed-loop episode depends
    on (as installed, in a fixed order): the world (envs) and the episode loop
    (evaluation/closed_loop.py), and for a shielded episode (``shielded``) the shields and the
    models too. A change there gives another digest; the summaries and reports of the
    evaluation, the CLI, apps, benchmarks, training and docs do not enter."""
    import vunet_gym.envs
    import vunet_gym.shields

    digest = hashlib.sha256()
    roots = (Path(vunet_gym.envs.__file__).parent,)
    if shielded:
        roots += (Path(vunet_gym.shields.__file__).parent, _PACKAGE / "models")
    files = [(root, path) for root in roots for path in sorted(root.rglob("*.py"))]
    files.append((_PACKAGE / "evaluation", _PACKAGE / "evaluation" / "closed_loop.py"))
    for root, path in files:
        digest.update(f"{root.name}/{path.relative_to(root)}".encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def git_commit() -> str:
    """The short commit of the checkout the package runs from, or "unknown" outside git."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True, cwd=_PACKAGE).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def source_checkout(package: Path | None = None) -> Path | None:
    """The source checkout the package ``package`` (default: this vunet_gym's folder) runs from
    (an editable install or the repository itself): its parent, if that holds the project's
    pyproject.toml; None for an installed package (e.g. from a wheel, in site-packages)."""
    root = (_PACKAGE if package is None else Path(package)).parent
    try:
        return root if 'name = "vunet-gym"' in (root / "pyproject.toml").read_text() else None
    except OSError:
        return None


def shipped_weights(stem: str) -> Path:
    """The shipped weights file ``vunet_gym/weights/<stem>.safetensors`` (e.g. "gonet-t")."""
    return WEIGHTS_DIR / f"{stem}.safetensors"


def weights_digest(*paths: Path) -> str:
    """First 12 hex digits of the SHA-256 of the weight files ``paths``, in order: tells results
    made with different weights apart. Raises FileNotFoundError if one is missing."""
    digest = hashlib.sha256()
    for path in paths:
        digest.update(Path(path).read_bytes())
    return digest.hexdigest()[:12]


def shipped_weights_digest(names: tuple[str, ...] = ("vunet", "gonet")) -> str:
    """:func:`weights_digest` of the shipped ``names`` weight files."""
    return weights_digest(*(shipped_weights(name) for name in names))
