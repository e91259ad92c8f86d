import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(scope="module")
def free_body():
    """The embedded free body (skips where its asset was not built)."""
    from idol_core.body import load_body

    try:
        return load_body("free")
    except FileNotFoundError:
        pytest.skip("free body asset not built")
