# A double pendulum from its URDF (example-robot-data): 2 joints, x = [q; v], u = tau.
# Features (6): 1/2 (q_i - q_ref,i)^2, 1/2 v_i^2, 1/2 tau_i^2 per joint.
/**:
  ros__parameters:
    system:
      urdf: example-robot-data:double_pendulum
      dt: 0.01
    features: {kind: joint_quadratic}
    normalization: {index: 4, value: 0.05}     # tau:joint1^2
    input: {mode: joint_states, velocity: true}  # joints: the URDF's
    demo:
      q_true: [1.5, 1.2, 0.3, 0.2, 0.05, 0.02]
      x0: [0.6, -0.4, 0.0, 0.0]
      steps: 60
      episode_steps: 60
      seed: 0
