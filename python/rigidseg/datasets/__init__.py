"""Animations to test and measure on: skinned characters (:mod:`~rigidseg.datasets.skinning`),
re-meshed frames (:mod:`~.remesh`) and the procedural figure (:mod:`~.synthetic`)."""
