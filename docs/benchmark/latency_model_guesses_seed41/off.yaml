controller: {v_max: 0.05, v_max_yaw: 0.5}
