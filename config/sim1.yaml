# Paper simulation 1 (Cao, Luo, Quan, CoDIT 2023, eq. 21): x+ = A x + B u, n=3, m=2,
# F = 1/2 [x1^2, x2^2, x3^2, u1^2, u2^2], q = [1, 4, 2, 3, 1], q_u2 = 1 known.
# The paper gives no x0; we use [1, 1, 1] (tests vary it).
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
    demo: {q_true: [1.0, 4.0, 2.0, 3.0, 1.0], x0: [1.0, 1.0, 1.0], steps: 50,
           noise_std: 0.0, seed: 0}
