# The default scenario (see drake_rodservo/config/scenario.py for every key and its unit).
rod:
  length: 0.5
  diameter: 0.006
  youngs_modulus: 600000000.0
  density: 1150.0
  num_links: 20
  damping: 0.02
  rest_curvature: 0.0
  clamp_position: [0.55, -0.3]
  clamp_angle_deg: 90.0
  height: 0.05
  grip_mass: 0.2
  color: [0.1, 0.3, 0.95, 1.0]
robot:
  start: [0.5, 0.06, 90.0]
  num_commands: 2
  kp: [10000.0, 10000.0, 8000.0, 1500.0, 1500.0, 800.0]
  kd: [240.0, 240.0, 200.0, 40.0, 40.0, 24.0]
  reflected_inertia: [0.4, 0.4, 0.3, 0.1, 0.1, 0.1]
  max_tool_speed: 0.1
  stretch_margin: 0.03
  min_clamp_distance: 0.1
camera:
  width: 640
  height: 480
  fov_y_deg: 50.0
  position: [0.45, -0.1, 0.75]
  rpy_deg: [180.0, 0.0, 90.0]
  rate_hz: 30.0
  renderer: vtk
  render_robot: true
  noise_std: 0.0
  noise_seed: 0
  table_as_background: true
plant: {time_step: 0.002, diff_ik_time_step: 0.01}
perception:
  num_points: 50
  rod_hsv_lower: [100, 120, 60]
  rod_hsv_upper: [130, 255, 255]
  marker_hsv_lower: [0, 150, 100]
  marker_hsv_upper: [10, 255, 255]
  opening_kernel: 3
  max_gap: 2.9
  roi_margin: 12
  sampling: uniform
  smoothing: 2.0
  refine_ends: true
  max_gap_fraction: 0.4
  min_visible_fraction: 0.5
  prior_std_px: 3.0
  point_std_px: 0.5
features:
  basis: bspline
  order: 8
  weights: []
  degree: 3
  frequency_scale: 1.0
estimator:
  kind: ukf
  initial_covariance: 1.0
  min_motion: 0.02
  min_visible_fraction: 0.6
  deadzone: 0.0
  oracle_every: 10
  oracle_step: 1.0
  initial_jacobian: zeros
  initial_jacobian_scale: 1.0
  seed: 0
  # each kind's own settings (core.estimators)
  ukf: {a: 1.0, U: 0.0001, dU: 0.0001, W: 0.0714}
  lkf: {Q: 0.0001, R: 0.0714}
  rls: {forgetting: 0.95, max_covariance: 10.0}
  broyden: {alpha: 0.1}
  window: {size: 20, min_excitation: 1.0}
babbling: {steps: 48, amplitude: 0.002, yaw_amplitude_deg: 1.0}
gain: {criterion: trust, scaling: bound, lambda0: 1.0, d: 1.0, eps: 0.01, w1: 0.5, w2: 0.5}
controller: {v_max: 0.01, v_max_yaw: 0.1, motion_unit: 0.001, yaw_unit: 0.01, tolerance_px: 2.0,
  settle_steps: 15, stall_window: 240, stall_improvement: 0.03, max_steps: 2400, law: qp,
  hold_steps: 60, hold_resumes: 2, stop_on_clip: true, diverged_ratio: 1.5, diverged_px: 10.0, lost_rod_frames: 30,
  hidden_weight: 0.1}
recovery: {max_attempts: 2, error_ratio: 1.3, error_px: 5.0, covariance_inflation: 10.0,
  stall_steps: 60}
task:
  target: [0.44, -0.02, 90.0]
  name: default
occluders: []
