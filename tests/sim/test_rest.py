"""``rest_drift``: an object left alone stays put, or is caught tipping."""

from __future__ import annotations

from graff.objects.asset import ObjectAsset
from graff.sim.rest import TIPPED_DEG, rest_drift


def test_a_block_on_its_base_stays_and_one_on_its_edge_tips(block: ObjectAsset) -> None:
    upright = rest_drift(block)
    assert upright.rests and upright.tilt_deg < 1.0 and upright.shift_m < 0.002
    on_edge = rest_drift(block.variant("edge", tilt_deg=45.0))
    assert not on_edge.rests and on_edge.tilt_deg > TIPPED_DEG
