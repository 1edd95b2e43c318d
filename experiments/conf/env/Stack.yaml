# robosuite task and robot; horizon in 20 Hz control steps (room for the expert's retries)
task: Stack
robot: Panda
horizon: 250
base_yaw_deg: 0.0
