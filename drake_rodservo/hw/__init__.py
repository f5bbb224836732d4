"""The real rig behind the simulation's ports: a UR arm (ur_rtde) and a camera (OpenCV)."""
