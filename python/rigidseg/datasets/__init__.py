"""Animations to test and measure on: skinned characters (:mod:`~rigidseg.datasets.skinning`,
reading :mod:`~.libigl_files`, interpolating in :mod:`~.se3`), re-meshed frames
(:mod:`~.remesh`, their truth and files :mod:`~.remesh_truth`) and the procedural figure
(:mod:`~.synthetic`)."""
