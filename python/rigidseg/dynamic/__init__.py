"""Dynamic meshes (one connectivity in every frame): the frame loop
(:mod:`~rigidseg.dynamic.loop`), the per-frame clustering (:mod:`~.clustering`), the
whole-sequence stages (:mod:`~.stages`, :mod:`~.sequence`, :mod:`~.boundary`,
:mod:`~.skin_assignment`), the per-window merges (:mod:`~.window_merge`,
:mod:`~.temporal`) and the clusters' rigid motions (:mod:`~.motions`).

The unconstrained methods (:mod:`rigidseg.unconstrained`) build on these; nothing here
imports them.
"""
