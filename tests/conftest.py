"""Shared pytest fixtures for rigidseg's test suite.

``shared_data`` points at the real mesh animations (``../shared/data`` in CI).
The folder is named by the environment variable ``RIGIDSEG_DATA``:

* unset      -> tests that use the fixture are skipped, with a visible reason;
* set but the folder does not exist -> those tests FAIL (a misconfigured CI must
  not silently pass by skipping).
"""

from __future__ import annotations

import os
import pathlib

import pytest

DATA_ENV = "RIGIDSEG_DATA"


@pytest.fixture(scope="session")
def shared_data() -> pathlib.Path:
    """Folder holding the shared data (``horse-gallop/``, ``skinned/``).

    Returns
    -------
    pathlib.Path
        The folder named by ``$RIGIDSEG_DATA``.
    """
    value = os.environ.get(DATA_ENV)
    if not value:
        pytest.skip(f"{DATA_ENV} is not set: real-data test skipped "
                    f"(set {DATA_ENV}=/path/to/shared/data to run it)")
    path = pathlib.Path(value).expanduser()
    if not path.is_dir():
        pytest.fail(f"{DATA_ENV}={value!r} is set but is not a folder", pytrace=False)
    return path
