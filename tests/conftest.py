import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture()
def workdir(tmp_path, monkeypatch):
    """A clean working directory with no tracking URI from the environment."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    return tmp_path


@pytest.fixture(scope="session", autouse=True)
def kitchen_data(tmp_path_factory):
    """A session data directory: 3 scripted kitchen demonstrations (built on first use), a small imported set
    for ``kitchen-real-v0`` and a small aim set, so no test builds the 566-demonstration or 45,000-tuple
    default."""
    root = tmp_path_factory.mktemp("data")
    os.environ["HARNESS_DATA_DIR"] = str(root)
    os.environ["HARNESS_KITCHEN_DEMOS"] = "3"
    # the aim game: 2 episodes of demonstrations (not the 45,000-tuple default), 5-second evaluation episodes
    os.environ["HARNESS_AIM_TUPLES"] = "960"
    os.environ["HARNESS_AIM_EPISODE_SECONDS"] = "5"
    from envs.kitchen.dataset import import_dataset
    from tests.kitchen_files import write_relay

    import_dataset(write_relay(root / "relay-src", demos=4, steps=30), name="kitchen-imported", root=root)
    return root
