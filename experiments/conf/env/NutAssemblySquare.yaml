# robosuite task and robot; horizon in 20 Hz control steps (room for the expert's retries)
task: NutAssemblySquare
robot: Panda
horizon: 400
base_yaw_deg: 0.0
