# The paper's configuration (Qi et al., Sections III-IV), for the reproduction: farthest
# point sampling of the raw skeleton (Section IV-A), NURBS features of order 8 (eq. 5, equal
# weights), the control law of eq. (30) clipped per coordinate, no recovery, RLS without a
# covariance bound. Measurement noise W = R = 20.7 px^2, measured by the same procedure as
# the default's: `rodservo noise --scenario models/paper.scenarios.yaml`. The arm is not
# rendered: the paper's method assumes a full, un-occluded view of the rod. The gain is the
# paper's FIX lambda = 2.8 in millimetre units (its IV-D).
camera: {render_robot: false}
perception: {sampling: fps, smoothing: 0.0, refine_ends: false}
features: {basis: nurbs, order: 8}
estimator: {ukf: {W: 20.7}, lkf: {R: 20.7}, rls: {max_covariance: 0.0}}
gain: {criterion: fix, scaling: fixed, lambda0: 2.8, d: 0.001}
controller: {law: clip, hidden_weight: 1.0}
recovery: {max_attempts: 0}
