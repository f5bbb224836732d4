# The servo commands x, y and yaw (q = 3): the target of fault case 2, made with the tool
# turned by 30 degrees, becomes reachable.
robot: {num_commands: 3}
task: {target: [0.50, 0.06, 120.0], name: yaw_q3}
