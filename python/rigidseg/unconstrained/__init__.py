"""Unconstrained sequences (each frame its own connectivity): registration
(:mod:`~rigidseg.unconstrained.matching`, its types and files :mod:`~.match_types` and
:mod:`~.match_files`, :mod:`~.registration_chain`), the paper's label transfer
(:mod:`~.transfer`, on :mod:`~.frame_pairs` and :mod:`~.label_carry`), tracking frame 0's vertices (:mod:`~.tracked`) and the
surface refinement (:mod:`~.surface`); :func:`segment_unconstrained` runs either method.
"""
from .segment import segment_unconstrained
from .transfer import carry_labels, chain_global_transforms

__all__ = ["segment_unconstrained", "carry_labels", "chain_global_transforms"]
