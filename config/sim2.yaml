# Paper simulation 2 (eq. 23): rank-2 A, constraint u_i > -0.2 on both controls.
# The paper gives no x0; x0 = [-1.4, 0.5, 0.1] makes the constraint active on
# steps 16-34 of 50, like the paper's shaded 15-35 s window (Fig. 5).
/**:
  ros__parameters:
    system:
      n: 3
      m: 2
      A: [0.9, 1.8, 0.0,
          0.13, 0.26, 0.0,
          0.38, 0.76, 1.0]
      B: [0.0284, 0.0142,
          0.0020, 0.0010,
          0.0056, -0.0028]
    features: {kind: diagonal}
    normalization: {index: 4, value: 1.0}
    constraints: {u_min: [-0.2, -0.2], tolerance: 1.0e-9}
    estimator: {max_cycle_steps: 200}
    demo: {q_true: [1.0, 4.0, 2.0, 3.0, 1.0], x0: [-1.4, 0.5, 0.1], steps: 50,
           noise_std: 0.0, seed: 0}
