"""star_twin.analysis.metrics.propeller_stress: RPM slew and direction reversals per thruster."""
import numpy as np
import pytest

from star_twin.analysis.metrics import REVERSAL_DEADBAND_RPM, propeller_stress


def test_slew_and_reversals_by_hand():
    t = np.arange(0.0, 60.0 + 1e-9, 0.1)                  # one minute at 10 Hz
    rpm = np.zeros((t.size, 8))
    rpm[:, 0] = 500.0                                      # steady: no slew, no reversal
    rpm[:, 1] = np.where(np.arange(t.size) % 2, 300.0, -300.0)   # flips every step
    rpm[:, 2] = np.arange(t.size) * 10.0                   # a ramp: 10 rpm per step
    rpm[::10, 3] = 100.0                                   # spikes: zero in between (no reversal)
    ps = propeller_stress(t, rpm, 0.0)
    assert ps["rpm_slew_rms"][0] == 0.0 and ps["reversals_per_min"][0] == 0.0
    assert ps["rpm_slew_rms"][1] == pytest.approx(600.0) and ps["rpm_slew_p99"][1] == pytest.approx(600.0)
    assert ps["reversals_per_min"][1] == pytest.approx(600.0)      # 600 sign changes in 1 min
    assert ps["rpm_slew_rms"][2] == pytest.approx(10.0) and ps["reversals_per_min"][2] == 0.0
    assert ps["reversals_per_min"][3] == 0.0 and ps["rpm_slew_p99"][3] == pytest.approx(100.0)
    assert ps["rpm_slew_rms_max"] == pytest.approx(600.0)
    assert ps["reversals_per_min_max"] == pytest.approx(600.0)


def test_deadband_and_engagement():
    t = np.arange(0.0, 30.0, 0.1)
    rpm = np.zeros((t.size, 8))
    rpm[:, 0] = np.where(np.arange(t.size) % 2, 0.5 * REVERSAL_DEADBAND_RPM, -0.5 * REVERSAL_DEADBAND_RPM)
    rpm[t < 10.0, 1] = np.where(np.arange(int(np.sum(t < 10.0))) % 2, 1000.0, -1000.0)
    ps = propeller_stress(t, rpm, 10.0)                    # chatter before engagement is not counted
    assert ps["reversals_per_min"][0] == 0.0               # inside the deadband: no direction
    assert ps["reversals_per_min"][1] == 0.0 and ps["rpm_slew_rms"][1] == 0.0
    none = propeller_stress(t, rpm, None)
    assert all(v is None for v in none.values())
