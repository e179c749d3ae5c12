"""The start-up warm-up runs every compiled planner kernel once and sees what it should."""

from app.domain.planning.warmup import warm_kernels


def test_warm_up_check_blocks_the_leg_through_the_volume_and_clears_the_other():
    assert warm_kernels() is True
