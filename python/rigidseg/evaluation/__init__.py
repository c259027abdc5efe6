"""Quality of a segmentation: the measures (:mod:`~rigidseg.evaluation.metrics`: FAE,
VAE, ARI, ERMS) and the ground truth of skinned animations (:mod:`~.truth`, its files
:mod:`~.truth_files`)."""
from .metrics import (Report, adjusted_rand_index, best_rigid_motions, cluster_count_difference, correct_vertices,
                      evaluate, frame_assignment_error, frame_assignment_errors, match_clusters, motions_from_moments,
                      rigid_reconstruction_error, score, vertex_assignment_errors)

__all__ = [
    "match_clusters", "frame_assignment_error", "correct_vertices", "frame_assignment_errors",
    "vertex_assignment_errors", "adjusted_rand_index", "cluster_count_difference", "best_rigid_motions",
    "motions_from_moments", "rigid_reconstruction_error", "Report", "evaluate", "score",
]
