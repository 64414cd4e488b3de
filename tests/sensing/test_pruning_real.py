"""v-disparity pruning on dynamic_traffic, measured against the renderer's segmentation."""

from __future__ import annotations

import gymnasium as gym

from stereoloc_gym.render.renderer import dynamic_label_mask
from stereoloc_gym.world.types import Label


def test_pruning_removes_dynamic_clutter_and_keeps_static_structure(capsys):
    """Share of dynamic-object pixels removed and of static pixels kept (valid SGBM
    pixels only: invalid pixels never reach the cost, pruned or not)."""
    env = gym.make(
        "stereoloc_gym:StereoLoc-v0",
        scenario="dynamic_traffic",
        episode_frames=40,
        divergence_m=1e6,
    )
    try:
        env.reset(seed=0)
        u = env.unwrapped
        dyn_total = dyn_removed = 0
        static_total = static_kept = 0
        parked_total = parked_kept = 0
        other_total = other_kept = 0
        for k in range(0, 40, 4):
            f = u.source.frame(k, labels=True)
            st = u.pipeline.process(f)
            dyn = dynamic_label_mask(f.labels) & st.valid
            static = ~dynamic_label_mask(f.labels) & (f.labels != Label.NONE) & st.valid
            parked = (f.labels == Label.PARKED_CAR) & st.valid
            dyn_total += int(dyn.sum())
            dyn_removed += int((dyn & ~st.keep).sum())
            static_total += int(static.sum())
            static_kept += int((static & st.keep).sum())
            parked_total += int(parked.sum())
            parked_kept += int((parked & st.keep).sum())
            other_total += int((static & ~parked).sum())
            other_kept += int((static & ~parked & st.keep).sum())
    finally:
        env.close()
    removed = dyn_removed / dyn_total
    kept = static_kept / static_total
    kept_unparked = other_kept / other_total
    with capsys.disabled():
        print(
            f"\n[pruning on dynamic_traffic, 10 frames] dynamic pixels removed {removed:.1%} "
            f"of {dyn_total}; static pixels kept {kept:.1%} of {static_total} "
            f"({kept_unparked:.1%} without parked cars); "
            f"parked cars (static, in the map) kept {parked_kept / max(parked_total, 1):.1%}"
        )
    assert dyn_total > 5000, "the scenario should show plenty of clutter"
    # achieved (column-run pruning): removed 92.4%, kept 90.7% (96.4% without parked
    # cars, which go with the clutter, as in the paper)
    assert removed > 0.87
    assert kept > 0.87
    assert kept_unparked > 0.93
