"""One process at a time writes an output folder: ``eval-shield``, ``generate``, ``train`` and
``train-rl`` lock theirs (``folder/.lock``, ``fcntl.flock``) before they read or write
anything; and ``train --publish`` writes into a source checkout's weights only."""

import fcntl
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from vunet_gym.cli import main
from vunet_gym.training import recipes

ROOT = Path(__file__).resolve().parent.parent


@contextmanager
def held(folder: Path) -> Iterator[None]:
    """``folder`` locked as another vunet-gym run holds it."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        yield


@pytest.mark.parametrize("argv, locked", [
    (["eval-shield", "--out", "{out}", "--scenarios", "Static", "--drivers", "careful",
      "--shields", "none", "--episodes", "1", "--max-steps", "2"], "{out}"),
    (["generate", "gs2", "--out", "{out}", "--episodes", "1", "--steps", "2"], "{out}/gs2"),
    (["train", "snet", "--data", "{out}/no-data", "--runs", "{out}"], "{out}/snet"),
    (["train-rl", "--out", "{out}", "--steps", "8"], "{out}/none-seed0"),
], ids=["eval-shield", "generate", "train", "train-rl"])
def test_a_folder_another_run_writes_is_refused(tmp_path, capsys, argv, locked):
    out = str(tmp_path / "out")
    with held(Path(locked.format(out=out))):
        assert main([a.format(out=out) for a in argv]) == 2
    err = capsys.readouterr().err
    assert f"{locked.format(out=out)} is in use by another process" in err
    assert len(err.strip().splitlines()) == 1  # one line, no traceback
    assert not (tmp_path / "out" / "results.json").exists()


def test_one_lock_helper_for_every_writer():
    """The writers share ``files.locked_folder`` (no copy of the lock code)."""
    sources = [ROOT / p for p in ("vunet_gym/evaluation/closed_loop.py",
                                  "vunet_gym/datasets/generate.py",
                                  "vunet_gym/training/recipes.py", "vunet_gym/training/rl.py")]
    assert all("locked_folder(" in s.read_text() for s in sources)
    assert [p for p in (ROOT / "vunet_gym").rglob("*.py") if "fcntl.flock" in p.read_text()] \
        == [ROOT / "vunet_gym" / "files.py"]


def test_publish_writes_into_a_source_checkout_only(monkeypatch, capsys, tmp_path):
    from vunet_gym import provenance

    assert provenance.source_checkout() == ROOT  # these tests run from the checkout
    assert recipes.default_weights_dir("runs", publish=True) == ROOT / "vunet_gym" / "weights"
    installed = tmp_path / "site-packages" / "vunet_gym"
    installed.mkdir(parents=True)
    assert provenance.source_checkout(installed) is None
    monkeypatch.setattr(provenance, "_PACKAGE", installed)  # as an installed wheel
    with pytest.raises(ValueError, match=r"--publish writes into a source checkout's "
                                         r"vunet_gym/weights.*--weights-dir"):
        recipes.default_weights_dir("runs", publish=True)
    assert main(["train", "snet", "--publish", "--data", str(tmp_path)]) == 2
    assert "--weights-dir" in capsys.readouterr().err
    assert not any(installed.iterdir())
