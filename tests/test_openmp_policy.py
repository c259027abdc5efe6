"""Idle OpenMP threads sleep by default, and a user's own policy is kept."""
import os
import subprocess
import sys

import pytest

PROBE = "import os, rigidseg; print('policy after import:', os.environ.get('OMP_WAIT_POLICY'))"


def _import_rigidseg(policy):
    env = dict(os.environ, OMP_DISPLAY_ENV="VERBOSE")
    env.pop("OMP_WAIT_POLICY", None)
    if policy is not None:
        env["OMP_WAIT_POLICY"] = policy
    run = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    spin = [line.split("=")[1].strip().strip("'") for line in run.stderr.splitlines() if "GOMP_SPINCOUNT" in line]
    if not spin:
        pytest.skip("the OpenMP runtime is not libgomp (no GOMP_SPINCOUNT in OMP_DISPLAY_ENV's report)")
    return int(spin[0]), run.stdout.strip()


def test_idle_threads_sleep_and_the_environment_is_restored():
    spin, out = _import_rigidseg(None)
    assert spin == 0  # libgomp's default spins 300000 times between parallel regions
    assert out == "policy after import: None"  # child processes and other libraries see no change


def test_a_users_policy_is_kept():
    spin, out = _import_rigidseg("ACTIVE")
    assert spin > 0
    assert out == "policy after import: ACTIVE"
