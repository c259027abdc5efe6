"""The unit of every :class:`~rigidseg.params.Params` field.

A segmentation should depend on how the surface moves, not on the units, placement or
triangulation it was exported with, so every number a user can set is measured in a unit
that does not change with them: a fraction of the surface area or of its square root, a
motion distance (rotations in radians, translations in a fraction of the bounding-box
diagonal), a ratio of two costs, a number of frames. :data:`UNITS` names each field's;
:data:`INVARIANT` lists the units allowed, and ``tests/test_params.py`` checks that every
field has one of them.
"""

#: The units a field may have: none depends on the model's units, placement or density.
INVARIANT = {
    "choice": "one of the listed values, or a switch",
    "frames": "a number of frames",
    "count": "a number of clusters, passes, restarts or iterations",
    "ratio": "a ratio of two costs, residuals or distances of the same kind",
    "area fraction": "a fraction of the surface area",
    "sqrt(area) fraction": "a fraction of the square root of the surface area",
    "motion distance": "rotation in radians plus translation in `length_unit`; the edge "
                       "weights also divide it by `edge_unit`'s scale",
    "vertex fraction": "a fraction of the vertices",
    "rings": "rings of mesh neighbours around a vertex (the finest local fit on noise-free "
             "motion; its metric size follows the density, which `edge_unit` accounts for)",
    "degrees": "an angle between normals",
    "patch radius": "a fraction of the registration level's patch radius",
    "seed": "a random seed",
    "frame selection": "input frames, START:STOP:STEP",
}

#: field -> its unit (a key of INVARIANT)
UNITS = {
    "mode": "choice", "sequence": "choice", "window": "frames", "motion": "choice", "distance": "choice",
    "length_unit": "choice", "eps": "motion distance", "edge_unit": "choice",
    "min_cluster_size": "area fraction", "eigengap_mode": "choice", "eigengap_threshold": "ratio",
    "max_clusters": "count", "num_clusters": "count", "merge_threshold": "motion distance",
    "skip_rigid": "choice", "rigid_tolerance": "sqrt(area) fraction", "recheck_growth": "ratio",
    "recheck_frames": "frames", "cut_contrast": "ratio", "split_passes": "count",
    "boundary_factor": "ratio", "boundary": "choice", "sequence_refine": "choice", "sequence_assign": "choice",
    "retry_eigengap_threshold": "ratio", "sequence_refine_frames": "frames",
    "sequence_refine_converged": "vertex fraction",
    "sequence_split_gain": "ratio", "sequence_merge_gain": "ratio", "fit_rings": "rings",
    "unconstrained_method": "choice", "unconstrained_boundaries": "choice", "unconstrained_tracking": "choice",
    "time_varying_method": "choice", "window_merge_ratio": "ratio", "window_merge_tolerance": "sqrt(area) fraction",
    "window_merge_bridges": "choice", "window_merge_soft_ratio": "ratio", "window_merge_gate": "ratio",
    "switch_cost": "frames", "kmeans_restarts": "count", "seed": "seed", "frames": "frame selection",
    "match_patch_radii": "sqrt(area) fraction", "match_iterations_per_level": "count",
    "match_rigidity_weight": "ratio", "match_robust_rigidity": "ratio", "match_point_to_point_weight": "ratio",
    "match_target_to_source_weight": "ratio", "match_max_normal_angle_deg": "degrees",
    "match_max_distance_factor": "patch radius", "match_prediction": "choice",
}
