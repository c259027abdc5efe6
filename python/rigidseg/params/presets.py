"""Named parameter sets (:meth:`Params.preset`) and the values :meth:`Params.resolve`
gives the fields left at None, per kind of input."""

KINDS = ("dynamic", "tracked", "transfer")

#: Params.resolve: the values of the fields left at None, per kind of input
AUTO = {
    "dynamic": {"eigengap_threshold": 3.0, "sequence_refine_converged": 0.001, "recheck_frames": 0,
                "sequence_merge_gain": 0.0, "window_merge_soft_ratio": 2.5},
    "tracked": {"eigengap_threshold": 2.0, "sequence_refine_converged": 0.005, "recheck_frames": 10,
                "sequence_merge_gain": 3.0, "window_merge_soft_ratio": 0.0},
    "transfer": {"eigengap_threshold": 2.0, "sequence_refine_converged": 0.005, "recheck_frames": 0,
                 "sequence_merge_gain": 0.0, "window_merge_soft_ratio": 0.0},
}

#: Fields of earlier releases -> the field that replaced them (a per-kind value left at
#: None), or None for an addition removed because it changed no result.
RETIRED = {"unconstrained_eigengap_threshold": "eigengap_threshold", "unconstrained_fit_rings": "fit_rings",
           "unconstrained_refine_converged": "sequence_refine_converged", "rigid_join": None}


def retired_message(name: str) -> str:
    """Why the retired field ``name`` is refused, and what to set instead."""
    new = RETIRED[name]
    instead = (f"set {new!r}, whose default now depends on the kind of input" if new else
               "it changed no result (bench/bench_knobs.py)")
    return f"parameter {name!r} was removed: {instead}"

#: name -> the values that differ from the defaults
PRESETS = {
    "default": {},
    "paper": {
        "time_varying_method": "stream", "unconstrained_method": "transfer",
        "min_cluster_size": 0.05, "skip_rigid": False, "cut_contrast": 0.0,
        "boundary": "none", "sequence_refine": "none", "sequence_split_gain": 0.0,
        "sequence_merge_gain": 0.0, "sequence_assign": "rigid", "retry_eigengap_threshold": 0.0,
        "switch_cost": 0.0, "recheck_growth": 0.0, "edge_unit": "edge",
    },
}
