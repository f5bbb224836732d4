controller: {v_max: 0.05, v_max_yaw: 0.5, frame_age: 2.0, arm_lag_s: 0.0}
