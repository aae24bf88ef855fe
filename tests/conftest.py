from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHOWS = ROOT / "configs" / "shows"
SHARED = ROOT.parent / "shared"


@pytest.fixture
def run_cli(capsys):
    """Run ``dls`` in-process; returns (exit code, stdout, stderr)."""
    from gcs.cli import main

    def run(*argv: str):
        code = main([str(a) for a in argv])
        out = capsys.readouterr()
        return code, out.out, out.err

    return run


def pytest_collection_modifyitems(config, items):
    """The slow flights first, so that the quick tests fill in after them: with xdist's work
    stealing (``--dist worksteal`` in pyproject's addopts) an idle worker takes tests queued for
    the other, instead of waiting out the last minutes alone (it did, for five of fifteen)."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
