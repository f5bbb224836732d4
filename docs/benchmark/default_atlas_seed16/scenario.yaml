rod:
  length: 0.5
  diameter: 0.006
  youngs_modulus: 600000000.0
  density: 1150.0
  num_links: 20
  damping: 0.02
  rest_curvature: 0.0
  stiffness_profile: []
  rest_curvature_profile: []
  yield_stress: 0.0
  hardening: 0.05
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
  crop_render: true
plant: {time_step: 0.002, diff_ik_time_step: 0.01, retries: 3, retry_factor: 4}
perception:
  num_points: 50
  rod_hsv_lower: [100, 120, 60]
  rod_hsv_upper: [130, 255, 255]
  color: fixed
  color_at: []
  marker_hsv_lower: [0, 150, 100]
  marker_hsv_upper: [10, 255, 255]
  opening_kernel: 3
  closing_kernel: 1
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
estimator: {kind: ukf, initial_covariance: 1.0, min_motion: 0.02, min_visible_fraction: 0.6,
  deadzone: 0.0, ukf_a: 1.0, ukf_U: 0.0001, ukf_dU: 0.0001, ukf_W: 0.0714, lkf_Q: 0.0001,
  lkf_R: 0.0714, rls_forgetting: 0.95, rls_max_covariance: 10.0, broyden_alpha: 0.1,
  window_size: 20, window_min_excitation: 1.0, oracle_every: 10, oracle_step: 1.0,
  initial_jacobian: zeros, initial_jacobian_scale: 1.0, seed: 0}
babbling: {steps: 48, amplitude: 0.002, yaw_amplitude_deg: 1.0}
gain: {criterion: trust, lambda0: 1.0, d: 1.0, scaling: bound, eps: 0.01, trust_margin: 0.05,
  w1: 0.5, w2: 0.5}
controller: {v_max: 0.01, v_max_yaw: 0.1, motion_unit: 0.001, yaw_unit: 0.01, tolerance_px: 2.0,
  settle_steps: 15, stall_window: 240, stall_improvement: 0.03, max_steps: 2400, law: qp,
  hold_steps: 60, hold_resumes: 2, stop_on_clip: true, diverged_ratio: 1.5, diverged_px: 10.0,
  lost_rod_frames: 30, hidden_weight: 0.1}
recovery: {max_attempts: 2, error_ratio: 1.3, error_px: 5.0, covariance_inflation: 10.0,
  stall_steps: 60, probe_radius: 0.02}
task:
  target: [0.44, -0.02, 90.0]
  name: default
  target_image: ''
  atlas: ''
occluders: []
twin:
  enabled: false
  frame_delay: [1, 3]
  command_lag_s: 0.1
  command_rate_hz: 125.0
  seed: 0
hardware:
  robot_host: ''
  camera: '0'
  mode: servoL
  rate_hz: 125.0
  lookahead_s: 0.1
  servo_gain: 300.0
  speed_gain: 5.0
  max_speed_m_s: 0.05
  base_pose: [0.0, 0.0, 0.0]
  tool_height: 0.2
  tool_rotation: [3.14159265, 0.0, 0.0]
  workspace: [0.3, 0.7, -0.3, 0.3]
  max_step_m: 0.002
  max_step_deg: 2.0
  start_tolerance_m: 0.005
  stale_command_s: 0.5
  camera_timeout_s: 2.0
