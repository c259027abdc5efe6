"""Named parameter sets (:meth:`Params.preset`) and the values :meth:`Params.resolve`
gives the fields left at None, per kind of input."""

KINDS = ("dynamic", "tracked", "transfer")

#: Params.resolve: the values of the fields left at None, per kind of input
AUTO = {
    "dynamic": {"recheck_frames": 0, "sequence_merge_gain": 0.0, "window_merge_soft_ratio": 2.5},
    "tracked": {"recheck_frames": 10, "sequence_merge_gain": 3.0, "window_merge_soft_ratio": 0.0},
    "transfer": {"recheck_frames": 0, "sequence_merge_gain": 0.0, "window_merge_soft_ratio": 0.0},
}

#: name -> the values that differ from the defaults
PRESETS = {
    "default": {},
    "paper": {
        "time_varying_method": "stream", "unconstrained_method": "transfer",
        "min_cluster_size": 0.05, "skip_rigid": False, "rigid_join": False, "cut_contrast": 0.0,
        "boundary": "none", "sequence_refine": "none", "sequence_split_gain": 0.0,
        "sequence_merge_gain": 0.0, "sequence_assign": "rigid", "retry_eigengap_threshold": 0.0,
        "switch_cost": 0.0, "recheck_growth": 0.0, "edge_unit": "edge",
    },
}
