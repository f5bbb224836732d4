"""The algorithm cores: numpy / OpenCV / scipy only, no pydrake and no config imports.

Each takes its settings explicitly (the defaults live once, in ``drake_rodservo.config``),
so the same code drives the simulation and a real robot:

- ``perception``: image -> ordered rod centerline (Section IV-A);
- ``features``: centerline -> regression features s (Section III-A);
- ``estimators``: online Jacobian estimation, UKF / LKF / RLS (Section III-B);
- ``gains``: auto-tuning of lambda, ISE / IAE / JEU (Section III-D);
- ``control``: the damped law of eq. (30) and its bound;
- ``workspace``: the set of grip poses the rod allows;
- ``babbling``: the initial exciting motions (Remark 2);
- ``rod_statics``: the discrete elastica of the rod (start shapes);
- ``servo``: one step of the whole per-frame servo policy.
"""
