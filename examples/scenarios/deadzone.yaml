# The paper's method plus a dead-zone in the Jacobian estimator (not in the paper): updates
# whose prediction error ||ds - J dr|| is below 7 px (about the NURBS features' noise) are
# skipped, so that noise cannot drive the estimate once the rod barely moves.
estimator: {deadzone: 7.0}
