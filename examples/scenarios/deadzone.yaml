# The paper's configuration (models/paper.scenarios.yaml) plus a dead-zone in the Jacobian
# estimator (not in the paper): updates whose prediction error ||ds - J dr|| is below 7 px
# (about the NURBS features' noise) are skipped, so that noise cannot drive the estimate
# once the rod barely moves.
perception: {sampling: fps, smoothing: 0.0, refine_ends: false}
features: {basis: nurbs, order: 8}
estimator: {ukf: {W: 20.7}, lkf: {R: 20.7}, rls: {max_covariance: 0.0}, deadzone: 7.0}
controller: {law: clip}
recovery: {max_attempts: 0}
