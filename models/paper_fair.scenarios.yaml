# The fair paper regime: the paper's configuration (paper.scenarios.yaml, loaded first) with
# the choices the paper leaves open set in its favour by a stated sweep,
# `rodservo experiment paper-sensitivity` (2026-12-15, docs/paper_sensitivity/): each choice
# varied alone from the literal regime on five calibration tasks (benchmark small tasks of
# seed 5, none of the six evaluated), the UKF, the reproduction's perturbation; per choice
# the value with the most runs that reached the tolerance (ties: the lower median error).
# Chosen: N = 150 centerline points (reached 3/5 against 2/5 at the paper's 50; the FPS
# features' noise W falls from 22.3 to 9.55 px^2, re-measured by `rodservo noise`'s
# procedure), U = dU = 0.01 (3/5 against 2/5); the camera's 640 x 480 (1280 x 960: 1/5) and
# babbling of 2 mm (5 mm: 1/5, 10 mm: 2/5 at a higher error) stay. The combination: 3/5
# reached, 2/5 converged and held (literal: 2/5, 1/5). The baselines' own settings (LKF's Q,
# RLS) are not tuned: only the paper's method is given its best chance.
perception: {num_points: 150}
estimator: {ukf: {U: 0.01, dU: 0.01, W: 9.55}, lkf: {R: 9.55}}
