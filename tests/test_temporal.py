"""Temporal coherence of time-varying groupings (rigidseg.dynamic.temporal) and what it does to a
time-varying segmentation: flickers go, lasting changes stay."""
import itertools

import numpy as np
import pytest

import rigidseg
from rigidseg.datasets.synthetic import articulated_figure
from rigidseg.dynamic.temporal import smooth_groupings, smooth_pair_states


def brute_force(raw, cost):
    """The optimum of smooth_pair_states by enumeration (short sequences)."""
    best = None
    for z in itertools.product([0, 1], repeat=len(raw)):
        z = np.array(z, bool)
        value = (z != raw).sum() + cost * (z[1:] != z[:-1]).sum()
        if best is None or value < best[0] - 1e-12:
            best = (value, z)
    return best[0]


@pytest.mark.parametrize("seed", range(6))
def test_pair_states_are_the_exact_optimum(seed):
    rng = np.random.default_rng(seed)
    raw = rng.random(11) < 0.5
    cost = float(rng.choice([0.5, 1.25, 2.0, 3.5]))
    z = smooth_pair_states(raw, cost)
    value = (z != raw).sum() + cost * (z[1:] != z[:-1]).sum()
    assert value == pytest.approx(brute_force(raw, cost))


def test_flicker_is_removed_and_a_lasting_change_is_kept():
    raw = np.array([0, 1, 0, 1, 0, 0, 0, 1, 1, 1, 1, 1, 1], bool)
    z = smooth_pair_states(raw, 1.5)
    assert z[:7].sum() == 0  # the one-frame flickers go
    assert z[7:].all()       # the change that lasts stays, at the frame it happened
    assert np.array_equal(smooth_pair_states(raw, 0.0), raw)


def test_groupings_rebuild_groups_named_after_their_largest_member():
    # clusters 1, 2, 3: 1 and 2 move together from frame 3 on, 3 flickers into them once
    owners = []
    for t in range(8):
        together = t >= 3
        o = {1: 1, 2: 1 if together else 2, 3: 1 if t == 5 else 3}
        owners.append(o)
    out = smooth_groupings(owners, sizes={1: 10.0, 2: 50.0, 3: 5.0}, switch_cost=1.5)
    assert [o[3] for o in out] == [3] * 8            # the flicker is gone
    assert all(o[1] == o[2] == 2 for o in out[3:])   # the group keeps its largest member's name
    assert all(o[1] == 1 and o[2] == 2 for o in out[:3])


def split_merge_events(seg):
    return [e for e in seg.events if e.get("reason") in ("static", "moving")]


def test_time_varying_mode_flickers_less_and_stays_as_accurate():
    from rigidseg.evaluation import frame_assignment_error

    fig = articulated_figure(num_vertices=1200, num_frames=30, seed=2, blend=0.12)  # soft skin flickers
    raw = rigidseg.segment(fig.vertices, faces=fig.faces, mode="time-varying", switch_cost=0.0)
    smooth = rigidseg.segment(fig.vertices, faces=fig.faces, mode="time-varying")
    assert len(split_merge_events(smooth)) < len(split_merge_events(raw))
    # global labels are the finest parts: frame errors against them only come from merges
    err = lambda seg: np.mean([frame_assignment_error(np.asarray(l), fig.parts) for l in seg.labels])  # noqa: E731
    assert err(smooth) <= err(raw) + 0.02
