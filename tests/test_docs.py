"""The docs: the Sphinx site builds with warnings as errors (API reference from the docstrings,
the guides, the figures, the examples), and the README is a user's document whose links and
commands hold."""

import importlib.util
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"
MISSING = [m for m in ("sphinx", "myst_parser", "furo") if importlib.util.find_spec(m) is None]
HISTORY = re.compile(r"\bsessions? \d+|\bissue \d+|\(session|work-log entry", re.I)


def user_pages() -> list[Path]:
    """The README, the docs pages and the examples: everything but the development log."""
    pages = [README, *DOCS.rglob("*.md"), *(ROOT / "examples").glob("*.py")]
    return [p for p in pages if p.name != "experiments.md" and "_build" not in p.parts]


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    if MISSING:
        pytest.skip(f"the docs build needs the [docs] extra (pip install -e '.[docs]'): "
                    f"{', '.join(MISSING)} not installed")
    out = tmp_path_factory.mktemp("html")
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b",
                           "html", str(DOCS), str(out)], cwd=ROOT, capture_output=True,
                          text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})
    print(f"sphinx-build: {time.perf_counter() - start:.1f} s")
    warnings = [line for line in done.stderr.splitlines() if "WARNING" in line or "ERROR" in line]
    assert done.returncode == 0 and not warnings, "\n".join(warnings) or done.stderr[-3000:]
    return out


def test_the_site_builds_without_warnings(site):
    assert (site / "index.html").is_file()
    for page in ("install", "quickstart", "examples", "environments", "shields", "rl", "data",
                 "models", "evaluation", "cluster", "results"):
        assert (site / "guides" / f"{page}.html").is_file(), page


@pytest.mark.parametrize("page, ids", [
    ("api/shields.html", ["vunet_gym.shields.floor_shield.FloorShield",
                          "vunet_gym.shields.vector.VecShield",
                          "vunet_gym.shields.vector.VectorShield",
                          "vunet_gym.shields.base.Shield",
                          "vunet_gym.shields.registry.make_shield"]),
    ("api/envs.html", ["vunet_gym.envs.world_env.WorldEnv",
                       "vunet_gym.envs.world_env.default_config",
                       "vunet_gym.envs.drivers.make_driver"]),
    ("api/vunet_gym.html", ["vunet_gym.models.pretrained.FloorNet",
                            "vunet_gym.datasets.readers.WindowDataset",
                            "vunet_gym.evaluation.closed_loop.EvalConfig",
                            "vunet_gym.datasets.generate.generate"]),
])
def test_the_api_reference_documents_the_public_names(site, page, ids):
    html = (site / page).read_text()
    missing = [i for i in ids if f'id="{i}"' not in html]
    assert not missing, f"{page} lacks {missing}"


def test_the_examples_and_figures_are_in_the_site(site):
    html = (site / "guides" / "examples.html").read_text()
    assert "StaticFloorShield" in html and "VecShield" in html  # literalinclude'd, not copied
    images = {p.name for p in (site / "_images").iterdir()}
    assert {"demo.gif", "floor_maps.png", "world_views.png", "data_montage.png"} <= images


def test_the_readme_is_short_and_names_the_commands_ci_runs():
    text = README.read_text()
    assert len(text.splitlines()) <= 350
    # .ci/run installs and tests as the README says
    assert ('python3 -m venv .venv && . .venv/bin/activate && pip install torch==2.13.0 && '
            'pip install -e ".[test]"') in text
    assert re.search(r"^pytest +#", text, re.M)
    assert "docs/demo.gif" in text.split("\n## ")[0]  # the demo at the top
    ci = (ROOT / ".ci" / "run").read_text()
    assert "pip install torch==2.13.0" in ci.replace("--quiet ", "")
    assert re.search(r"^python -m pytest$", ci, re.M)


def test_the_readme_links_resolve():
    text = README.read_text()
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    assert targets
    missing = [t for t in targets if not t.startswith("http") and not (ROOT / t).exists()]
    assert not missing


def test_no_user_page_tells_the_history():
    """The development history lives in docs/experiments.md, by date and commit."""
    hits = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}" for p in user_pages()
            for n, line in enumerate(p.read_text().splitlines(), 1) if HISTORY.search(line)]
    assert not hits, "\n".join(hits)


def test_the_development_log_is_headed_by_date_not_by_number():
    heads = [line for line in (DOCS / "experiments.md").read_text().splitlines()
             if line.startswith("## ") or line.startswith("### ")]
    assert heads
    assert not [h for h in heads if re.search(r"\bsessions? \d", h, re.I)]
