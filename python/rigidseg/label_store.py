"""Per-frame labels kept in a temporary file instead of memory (:class:`LabelStore`)."""
from __future__ import annotations

from collections.abc import Sequence as SequenceABC
from typing import List, Optional, Tuple

import numpy as np


class LabelStore(SequenceABC):
    """Per-frame labels kept out of memory, for :attr:`Segmentation.labels` of long
    sequences: each frame's labels are appended (as int32) to an anonymous temporary file,
    a frame equal to the one before it is stored once, and ``store[k]`` reads frame ``k``
    back. Memory stays one frame whatever the number of frames.

    Examples
    --------
    >>> import numpy as np
    >>> store = LabelStore()
    >>> for k in range(3):
    ...     store.append(np.array([0, 0, 1]) if k < 2 else np.array([0, 1, 1]))
    >>> len(store), store[1].tolist(), store[2].tolist(), store.stored
    (3, [0, 0, 1], [0, 1, 1], 2)
    """

    def __init__(self):
        import tempfile

        self._fh = tempfile.TemporaryFile(prefix="rigidseg-labels-")  # removed when closed, or when the process dies
        self._where: List[Tuple[int, int]] = []  # per frame: byte offset, count
        self._last: Optional[np.ndarray] = None
        self.stored = 0  # distinct frames written

    def append(self, labels: np.ndarray) -> None:
        """Add the next frame's labels (stored as int32; a repeat of the last frame costs nothing)."""
        a = np.ascontiguousarray(labels, dtype=np.int32)
        if self._last is not None and np.array_equal(self._last, a):
            self._where.append(self._where[-1])
            return
        self._fh.seek(0, 2)
        self._where.append((self._fh.tell(), a.size))
        self._fh.write(a.tobytes())
        self._last = a.copy()
        self.stored += 1

    def __len__(self) -> int:
        return len(self._where)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        offset, count = self._where[index]
        self._fh.seek(offset)
        return np.frombuffer(self._fh.read(4 * count), dtype=np.int32)
