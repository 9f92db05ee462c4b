# robot_bridge: camera, preprocessing, App. C feedback, the 10 Hz loop, reps-robot-bridge.
