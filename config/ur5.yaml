# A UR5 arm from its URDF (example-robot-data), estimated from its joint states.
# Dynamics: Pinocchio, x = [q; v] (6 + 6), u = tau (6), dt = 0.01, semi-implicit Euler.
# Features (19, in this order): 1/2 (q_i - q_ref,i)^2, 1/2 v_i^2, 1/2 tau_i^2 per joint,
# then 1/2 |p_tool0(q) - target|^2 (the end-effector term).
# The robot planner (robot_planner) plans Crocoddyl FDDP episodes on demo.q_true and
# publishes them on joint_states; sioc simulate writes one episode.
/**:
  ros__parameters:
    system:
      urdf: example-robot-data:ur5     # or a path, relative to this file
      dt: 0.01
      integrator: euler
    features:
      kind: joint_quadratic
      frame: tool0
      target: [0.4, 0.2, 0.5]
    # the known weight: tau:shoulder_pan_joint^2
    normalization: {index: 12, value: 0.05}
    estimator: {max_cycle_steps: 200}
    # the estimator reads joint_states as a robot driver publishes it: x = position then
    # velocity, u = effort of the URDF's joints (input.state_joints / control_joints
    # default to them), found by name in any order, other joints ignored
    input: {mode: joint_states, velocity: true, gap_factor: 1.5}
    demo:
      #        q: shoulder_pan shoulder_lift elbow wrist_1 wrist_2 wrist_3
      q_true: [1.5, 1.2, 1.0, 1.8, 1.4, 1.6,
               0.3, 0.2, 0.25, 0.4, 0.15, 0.35,       # v
               0.05, 0.02, 0.04, 0.08, 0.06, 0.03,    # tau
               5.0]                                   # end effector
      x0: [0.5, -0.8, 0.6, -0.4, 0.7, -0.3,
           0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      steps: 100               # sioc simulate: one episode of this many pairs
      episode_steps: 100       # robot_planner: pairs per episode (then a new random start)
      seed: 0
      max_steps: 0             # robot_planner: 0 publishes until stopped
