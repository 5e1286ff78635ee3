# The live demo (bash scripts/demo.sh; ros2 launch sioc_ros demo.launch.xml): the paper's
# simulation 1 system (eq. 21) driven by the demo LQR publisher, estimated live.
# One file for both nodes (/**): the estimator reads system/normalization/estimator/input,
# the publisher reads system/constraints/demo/input (input.mode must agree).
/**:
  ros__parameters:
    system:
      n: 3
      m: 2
      A: [0.9654, 5.4572, 0.0,
          -0.0013, 0.9545, 0.0,
          -0.0038, 5.5437, 1.0]
      B: [0.0284, 0.0142,
          0.020, 0.010,
          0.056, 0.028]
    features: {kind: diagonal}
    normalization: {index: 4, value: 1.0}
    estimator: {max_cycle_steps: 200}
    input:
      mode: stamped            # stamped (JointState, header.stamp) | array (Float64MultiArray)
      slop: 0.0                # exact stamp match
      buffer: 10
      max_age: 1.0
      gap_factor: 1.5          # period learned from the stamps (input.period unset)
    diagnostics: {period: 1.0, warn_after: 10.0}
    demo:
      q_true: [1.0, 4.0, 2.0, 3.0, 1.0]
      x0: [1.0, 1.0, 1.0]
      noise_std: 0.0
      seed: 0
      rate: 50.0               # pairs per second
      episode_steps: 40        # new random x0 (same norm) every 40 steps
      min_norm: 1.0e-3
      max_steps: 0             # 0: publish until stopped
