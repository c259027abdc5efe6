"""Pair registrations chained by motion prediction (``MatchOptions.prediction = "velocity"``).

Pair k's registration starts also from frame k moved by pair k-1's displacements. Only
the *coarse* stage of a registration (its rigid levels and its first non-rigid level,
where the C++ registration chooses between the two starts) needs the prediction, and
the prediction only needs the previous pair's coarse result: so the coarse stages form
a chain, one after another, while the fine stages (the remaining, costlier levels,
started from the coarse result: the same computation as one uninterrupted
registration) run in parallel as soon as their coarse stage is done. The chain is
driven by the executor's completion callbacks, so it advances while the caller is busy
segmenting.

Frames are read by the caller (:func:`rigidseg.unconstrained.matching.iter_matches`, the only reader
of its frame source) and handed over with :meth:`PredictedChain.offer`; the chain never
runs further than the frames offered, which bounds its memory.
"""
from __future__ import annotations

import threading
from concurrent.futures import Executor, Future
from typing import Callable, Dict, Optional, Tuple

import numpy as np

__all__ = ["PredictedChain", "split_levels", "constant_velocity"]

Mesh = Tuple[np.ndarray, np.ndarray]


def split_levels(radii) -> Optional[Tuple[tuple, tuple]]:
    """``(coarse, fine)`` patch radii: up to and including the first non-rigid level, and
    the rest; None when there is no non-rigid level (a prediction is then of no use)."""
    radii = tuple(float(r) for r in radii)
    for i, r in enumerate(radii):
        if 0.0 < r < 1e6:
            return radii[:i + 1], radii[i + 1:]
    return None


def constant_velocity(vertices: np.ndarray, source: np.ndarray, registered: np.ndarray,
                      backward: np.ndarray) -> np.ndarray:
    """Frame k's ``vertices`` moved by pair k-1's displacements ``registered - source``:
    each vertex takes the displacement of its backward-map vertex of F'_{k-1}."""
    disp = np.asarray(registered, dtype=np.float64) - np.asarray(source, dtype=np.float64)
    return np.asarray(vertices, dtype=np.float64) + disp[np.asarray(backward)]


class PredictedChain:
    """Coarse stages in a chain, fine stages in parallel (see the module notes).

    Parameters
    ----------
    executor : concurrent.futures.Executor
    job : callable
        ``job(sv, sf, tv, tf, options, predicted, initial, coarse_stage) -> dict`` with
        ``registered``, ``forward``, ``backward``, ``seconds`` and ``used_prediction``
        (picklable, module level: :func:`rigidseg.unconstrained.matching._register_job`).
    coarse, fine : dict
        ``MatchOptions`` fields of the two stages (``fine`` None: no fine stage).
    """

    def __init__(self, executor: Executor, job: Callable, coarse: Dict, fine: Optional[Dict]):
        self._executor, self._job = executor, job
        self._coarse, self._fine = coarse, fine
        self._cond = threading.Condition()
        self._meshes: Dict[int, Mesh] = {}
        self._predicted: Dict[int, np.ndarray] = {}
        self._done: Dict[int, Future] = {}     # pair -> future of its last stage
        self._coarse_out: Dict[int, Tuple[float, bool]] = {}  # pair -> coarse (seconds, used_prediction)
        self._next = 0                         # next pair whose coarse stage is submitted
        self._busy = False                     # a coarse stage is running
        self._closed = False
        self._error: Optional[BaseException] = None  # why the chain stopped early

    # ----------------------------------------------------------------- caller side
    def offer(self, i: int, mesh: Mesh) -> None:
        """Frame i's checked ``(vertices, faces)``; frames are offered in order."""
        with self._cond:
            self._meshes[i] = mesh
            self._pump()

    def result(self, k: int) -> Dict:
        """Pair k's registration (blocks; raises the stage's error). Frames k and k+1
        must have been offered."""
        with self._cond:
            while k not in self._done:
                if self._error is not None:
                    raise self._error
                self._cond.wait()
            fut = self._done.pop(k)
            coarse = self._coarse_out.pop(k, None)
        out = dict(fut.result())
        if coarse is not None:  # the fine stage's result, plus the coarse stage's share
            out["seconds"] = float(out["seconds"]) + coarse[0]
            out["used_prediction"] = coarse[1]
        return out

    def drop(self, i: int) -> None:
        """Forget frame i (pair i is done)."""
        with self._cond:
            self._meshes.pop(i, None)

    def close(self) -> None:
        """Submit nothing more (completion callbacks that arrive later do nothing)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    # ----------------------------------------------------------------- chain side
    def _pump(self) -> None:
        """Submit the next coarse stage if nothing runs and its inputs are there (locked)."""
        k = self._next
        if self._closed or self._busy or k not in self._meshes or k + 1 not in self._meshes:
            return
        if k > 0 and k not in self._predicted:
            return
        self._busy = True
        (sv, sf), (tv, tf) = self._meshes[k], self._meshes[k + 1]
        fut = self._executor.submit(self._job, sv, sf, tv, tf, self._coarse, self._predicted.pop(k, None), None,
                                    self._fine is not None)
        fut.add_done_callback(lambda f, k=k: self._coarse_done(k, f))

    def _coarse_done(self, k: int, fut: Future) -> None:
        with self._cond:
            try:
                if self._closed:
                    return
                if fut.exception() is not None:  # the caller sees the error at pair k
                    self._done[k] = fut
                    self._closed = True
                    return
                out = fut.result()
                (sv, sf), (tv, tf) = self._meshes[k], self._meshes[k + 1]
                coarse = np.asarray(out["registered"])
                if self._fine is None:
                    self._done[k] = fut
                else:
                    self._coarse_out[k] = (float(out["seconds"]), bool(out["used_prediction"]))
                    self._done[k] = self._executor.submit(self._job, sv, sf, tv, tf, self._fine, None, coarse)
                self._predicted[k + 1] = constant_velocity(tv, sv, coarse, out["backward"])
                self._next, self._busy = k + 1, False
                self._pump()
            except BaseException as exc:  # e.g. the executor shut down: the caller sees it
                self._error = exc
                self._closed = True
            finally:
                self._cond.notify_all()
