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


BLENDER_ENV = "RIGIDSEG_BLENDER"


@pytest.fixture(scope="session")
def blender_python() -> str:
    """A Python with ``bpy`` (``.venv-blender``, which ``bash dev.sh test`` makes), or a
    Blender executable, from ``$RIGIDSEG_BLENDER``; exported to the readers through the
    same variable.

    Skipped with a visible reason when there is none, except under CI (``CI`` set),
    where a missing Blender is a failure: CI installs it.
    """
    value = os.environ.get(BLENDER_ENV)
    if not value:
        local = pathlib.Path(__file__).resolve().parents[1] / ".venv-blender" / "bin" / "python"
        value = str(local) if local.is_file() else ""
    if not value:
        message = (f"no Blender: {BLENDER_ENV} is unset and there is no .venv-blender "
                   "(bash dev.sh blender makes it)")
        if os.environ.get("CI"):
            pytest.fail(message, pytrace=False)
        pytest.skip(message)
    os.environ[BLENDER_ENV] = value
    return value
