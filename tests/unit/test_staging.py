"""A grid cleans up only its own staging directories: a second grid running from the same working
directory keeps its jobs in flight."""

from harness.executor import _clean


def test_a_grid_removes_its_own_staging_and_leaves_another_grids(tmp_path):
    root = tmp_path / "staging"
    (root / "mine").mkdir(parents=True)
    (root / "mine" / "model.pt").write_text("x")
    (root / "theirs").mkdir()
    (root / "theirs" / "model.pt").write_text("y")
    _clean(root, ["mine"])
    assert not (root / "mine").exists()
    assert (root / "theirs" / "model.pt").read_text() == "y"
    _clean(root, ["theirs"])
    assert not root.exists()  # the last grid out removes the root
