# robosuite task and robot; horizon in 20 Hz control steps (room for the expert's retries)
task: Lift
robot: Panda
horizon: 150
base_yaw_deg: 0.0
