"""Robot descriptions without a simulator: URDF kinematics and collision hulls
(:mod:`useek.robot.urdf`), the Franka Panda used throughout (:mod:`useek.robot.panda`) and joint
state files (:mod:`useek.robot.state`)."""
