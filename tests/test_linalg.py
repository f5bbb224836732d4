"""core.linalg: the conditioned solve that behaves the same on every BLAS kernel."""

import numpy as np
import pytest

from drake_rodservo.core.linalg import (
    SingularMatrixError,
    check_conditioned,
    condition_number,
    inverse,
    solve,
)


def test_solve_matches_numpy_on_a_well_conditioned_matrix():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(5, 5)) + 5 * np.eye(5)
    b = rng.normal(size=(5, 2))
    np.testing.assert_array_equal(solve(A, b, "A"), np.linalg.solve(A, b))
    np.testing.assert_array_equal(inverse(A, "A"), np.linalg.inv(A))


@pytest.mark.parametrize(
    "A",
    [
        np.zeros((3, 3)),
        np.ones((3, 3)),  # rank 1: exact zero pivots or round-off, depending on the kernel
        np.diag([1.0, 1.0, 1e-14]),
        np.array([[1.0, 2.0], [2.0, 4.0 + 1e-15]]),
        np.array([[1.0, np.nan], [0.0, 1.0]]),
    ],
)
def test_a_singular_or_non_finite_matrix_is_refused_by_name(A):
    with pytest.raises(SingularMatrixError, match="the test matrix is singular"):
        solve(A, np.ones(len(A)), "the test matrix")
    with pytest.raises(SingularMatrixError, match="condition number"):
        inverse(A, "the test matrix")


def test_the_cutoff_is_the_stated_one_and_applies_to_stacks():
    A = np.diag([1.0, 1e-9])
    solve(A, np.ones(2), "A")  # cond 1e9 < 1e12
    with pytest.raises(SingularMatrixError, match="1e\\+08"):
        solve(A, np.ones(2), "A", rcond=1e-8)
    stack = np.stack([np.eye(2), np.diag([1.0, 0.0])])
    assert np.isinf(condition_number(stack)[1])
    with pytest.raises(SingularMatrixError):
        check_conditioned(stack, "the stack")
    with pytest.raises(SingularMatrixError, match="square"):
        check_conditioned(np.ones((2, 3)), "a wide matrix")


def test_no_solve_of_a_normal_matrix_bypasses_the_helper():
    """Every np.linalg.solve / inv in the package sits behind core.linalg's check (or is a
    second solve with a matrix the line before checked)."""
    import re
    from pathlib import Path

    import drake_rodservo

    root = Path(drake_rodservo.__file__).parent
    bare = []
    for path in root.rglob("*.py"):
        if path.name == "linalg.py":
            continue
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if re.search(r"np\.linalg\.(solve|inv)\(", line) and "checked" not in line:
                bare.append(f"{path.relative_to(root)}:{number}")
    assert bare == []
