import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_rodservo.core.workspace import WorkspaceGuard

GUARD = WorkspaceGuard(clamp_xy=np.array([0.5, -0.3]), max_distance=0.47, min_distance=0.1)


@settings(max_examples=200, deadline=None)
@given(st.floats(-2, 2), st.floats(-2, 2))
def test_clipped_commands_lie_in_the_annulus(x, y):
    r, clipped = GUARD.clip([x, y])
    d = np.hypot(*(r - GUARD.clamp_xy))
    assert GUARD.min_distance - 1e-12 <= d <= GUARD.max_distance + 1e-12
    assert clipped == (not np.allclose(r, [x, y]))


def test_inside_commands_pass_unchanged_and_yaw_is_kept():
    r, clipped = GUARD.clip([0.5, 0.0, 1.2])
    assert not clipped
    np.testing.assert_array_equal(r, [0.5, 0.0, 1.2])
    r, clipped = GUARD.clip([0.5, 0.5, 1.2])
    assert clipped and r[2] == 1.2


def test_nan_command_is_refused():
    with pytest.raises(ValueError, match="not finite"):
        GUARD.clip([np.nan, 0.0])
