# The paper's configuration (Qi et al., Section IV): NURBS features of order 8 (eq. 5, equal
# weights), the control law of eq. (30) clipped per coordinate, no recovery, RLS without a
# covariance bound. Measurement noise W = R = 11.8 px^2, set by the same procedure as the
# default's (`rodservo noise --scenario examples/scenarios/paper.yaml`).
features: {basis: nurbs, order: 8}
estimator: {ukf_W: 11.8, lkf_R: 11.8, rls_max_covariance: 0.0}
controller: {law: clip}
recovery: {max_attempts: 0}
