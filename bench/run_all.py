"""Run every benchmark in bench/ (speed, quality, matching, unconstrained, triangulation, invariance, noise,
additions, batch) with default settings."""
import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent
SCRIPTS = ["bench_speed.py", "bench_quality.py", "bench_matching.py", "bench_unconstrained.py", "bench_triangulation.py",
           "bench_invariance.py", "bench_noise.py", "bench_knobs.py", "bench_batch.py"]

if __name__ == "__main__":
    code = 0
    for name in SCRIPTS:
        if (HERE / name).exists():
            print(f"\n===== {name}", flush=True)
            code |= subprocess.call([sys.executable, str(HERE / name), *sys.argv[1:]])
    sys.exit(code)
