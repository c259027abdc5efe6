"""Dynamic meshes (one connectivity in every frame): the frame loop
(:mod:`~rigidseg.dynamic.loop`) and the state it carries (:mod:`~.frame_state`), the
per-frame clustering (:mod:`~.clustering`), the whole-sequence stages (:mod:`~.stages`,
:mod:`~.sequence`, :mod:`~.skin_assignment`), the boundary refinement (:mod:`~.boundary`,
on :mod:`~.data_cost`, :mod:`~.label_graph` and :mod:`~.split_merge`), the per-window
merges (:mod:`~.window_merge`, :mod:`~.temporal`) and the clusters' rigid motions
(:mod:`~.motions`).

The unconstrained methods (:mod:`rigidseg.unconstrained`) build on these; nothing here
imports them.
"""
