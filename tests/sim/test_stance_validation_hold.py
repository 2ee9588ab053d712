"""The stance rig's bumpless gain switch (``hold_settled``) against the legacy switch.

The standing robot settles off the pose (the feet's forces are not the minimum-norm ones the
feedforward assumes), so switching KFE to Kp 165 on that error saturates a torque in a loop
that is stable (the model's ceiling is about 180): the legacy ``kp_high`` onsets are such
saturations. Held about the settled pose the same gain neither saturates nor oscillates.
"""

from __future__ import annotations

import numpy as np

from toolkit.sim.stance_validation import StanceConfig, StanceRig
from toolkit.sim.validation import oscillates


def test_bumpless_switch_removes_the_settling_step(solo12) -> None:
    gains = (165.0, 0.0, 0.3)
    with StanceRig(solo12, 0.0) as rig:
        legacy, legacy_sat = rig.run("KFE", gains, 1e-4, 400)
    with StanceRig(solo12, 0.0, hold_settled=True) as rig:
        held, held_sat = rig.run("KFE", gains, 1e-4, 400)
    # Settled 0.01-0.02 rad off the pose; about the settled pose the run starts at zero.
    assert 0.01 < float(np.abs(legacy[0]).min()) < 0.03
    assert float(np.abs(held[0]).max()) < 1e-9
    assert legacy_sat and not held_sat
    for j in range(4):
        assert not oscillates(held[:, j], 1e-3, 0.1, held_sat)[0]
    assert StanceConfig(hold_settled=True).as_dict()["hold_settled"] is True
