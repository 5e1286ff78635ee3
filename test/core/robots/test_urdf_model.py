"""URDF models (sioc_core.robots): exact Jacobians, Crocoddyl optima, identification.

Pinocchio and Crocoddyl are installed by scripts/setup.sh (the ``robots`` extra): these
tests fail, never skip, without them.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from sioc_core import SIOC, ModelError, Normalization, batch
from sioc_core.models import check_model
from sioc_core.robots import URDFModel, example_urdf, plan_episode, urdf_model

DT = 0.01
#: (example-robot-data name, end-effector frame or None, target)
ROBOTS = {
    'double_pendulum': ('double_pendulum', None, None),
    'ur5': ('ur5', 'tool0', [0.4, 0.2, 0.5]),
    'xarm7': ('xarm7', 'link7', [0.3, -0.2, 0.4]),
}


def central_difference(fun, z: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """Jacobian of ``fun`` at ``z`` by central differences (relative step)."""
    cols = []
    for j in range(z.shape[0]):
        h = step * max(1.0, abs(float(z[j])))
        e = np.zeros_like(z)
        e[j] = h
        cols.append((fun(z + e) - fun(z - e)) / (2.0 * h))
    return np.stack(cols, axis=1)


def make(key: str, **kw: object) -> URDFModel:
    name, frame, target = ROBOTS[key]
    return URDFModel(example_urdf(name), DT, frame=frame, target=target, **kw)  # type: ignore[arg-type]


def true_weights(model: URDFModel, rng: np.random.Generator) -> np.ndarray:
    """Positive weights: q in [1, 2], v in [0.1, 0.5], τ in [0.01, 0.1], end effector 5."""
    nv = model.nv
    q = np.concatenate((rng.uniform(1.0, 2.0, nv), rng.uniform(0.1, 0.5, nv),
                        rng.uniform(0.01, 0.1, nv)))
    return np.append(q, 5.0) if model.frame is not None else q


def random_start(model: URDFModel, rng: np.random.Generator) -> np.ndarray:
    return np.concatenate((rng.uniform(-1.0, 1.0, model.nv), rng.uniform(-1.0, 1.0, model.nv)))


# ---------------------------------------------------------------------------- the model
@pytest.mark.parametrize('key', sorted(ROBOTS))
def test_jacobians_match_central_differences(key: str) -> None:
    model = make(key, q_ref=np.linspace(-0.3, 0.3, 7)[:len(make(key).joints)])
    check_model(model, key)
    rng = np.random.default_rng(3)
    for _ in range(3):
        x, u = random_start(model, rng), rng.normal(size=model.m)
        fx, fu, Fx, Fu = model.jacobians(x, u)
        cases = [(fx, lambda z, u=u: model.f(z, u), x), (fu, lambda z, x=x: model.f(x, z), u),
                 (Fx, lambda z, u=u: model.F(z, u), x), (Fu, lambda z, x=x: model.F(x, z), u)]
        for exact, fun, z in cases:
            fd = central_difference(fun, z)
            err = np.abs(exact - fd).max() / np.abs(exact).max()
            assert err < 1e-7, (key, err)  # measured 1e-11 ... 7e-10
        Mt, S = model.stage_rows(x, u)
        np.testing.assert_allclose(Mt, np.hstack((fx.T, Fx.T)), rtol=0, atol=1e-13)
        np.testing.assert_allclose(S, np.hstack((fu.T, Fu.T)), rtol=0, atol=1e-13)


def test_features_labels_and_dimensions() -> None:
    import pinocchio as pin

    model = make('ur5', q_ref=[0.1, -0.2, 0.3, 0.0, 0.5, -0.6])
    joints = ['shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
              'wrist_2_joint', 'wrist_3_joint']
    assert model.joints == joints
    assert (model.n, model.m, model.n_f) == (12, 6, 19)
    assert model.labels == ([f'q:{j}^2' for j in joints] + [f'v:{j}^2' for j in joints]
                            + [f'tau:{j}^2' for j in joints] + ['ee:tool0^2'])
    np.testing.assert_array_equal(model.gravity, [0.0, 0.0, -9.81])
    rng = np.random.default_rng(0)
    x, u = random_start(model, rng), rng.normal(size=6)
    data = model.pin_model.createData()
    pin.framesForwardKinematics(model.pin_model, data, x[:6])
    p = data.oMf[model.pin_model.getFrameId('tool0')].translation
    expected = 0.5 * np.concatenate(((x[:6] - model.q_ref) ** 2, x[6:] ** 2, u ** 2,
                                     [np.sum((p - model.target) ** 2)]))
    np.testing.assert_allclose(model.F(x, u), expected, rtol=1e-14, atol=0)
    plain = make('double_pendulum')
    assert (plain.n, plain.m, plain.n_f) == (4, 2, 6)
    assert plain.labels == ['q:joint1^2', 'q:joint2^2', 'v:joint1^2', 'v:joint2^2',
                            'tau:joint1^2', 'tau:joint2^2']


@pytest.mark.parametrize('key', ['double_pendulum', 'ur5'])
def test_step_and_derivatives_are_crocoddyls_euler(key: str) -> None:
    """f, fx, fu equal Crocoddyl's IntegratedActionModelEuler (calc, calcDiff)."""
    import crocoddyl as croc

    model = make(key)
    state = croc.StateMultibody(model.pin_model)
    dam = croc.DifferentialActionModelFreeFwdDynamics(
        state, croc.ActuationModelFull(state), croc.CostModelSum(state, model.m))
    iam = croc.IntegratedActionModelEuler(dam, DT)
    data = iam.createData()
    rng = np.random.default_rng(5)
    for _ in range(3):
        x, u = random_start(model, rng), rng.normal(size=model.m)
        iam.calc(data, x, u)
        iam.calcDiff(data, x, u)
        fx, fu = model.fx(x, u), model.fu(x, u)
        np.testing.assert_allclose(model.f(x, u), data.xnext, rtol=1e-13, atol=1e-13)
        assert np.abs(fx - data.Fx).max() <= 1e-12 * np.abs(fx).max()
        assert np.abs(fu - data.Fu).max() <= 1e-12 * np.abs(fu).max()


# ---------------------------------------------------------------------------- Crocoddyl data
def pmp_residuals(model: URDFModel, q: np.ndarray, ep: object,
                  terminal_weight: float = 1.0) -> tuple[float, float, float]:
    """(dynamics, stationarity, costate) residuals of an episode under the model's PMP.

    λ_K = terminal_weight·Fx(x_K, 0)ᵀq, then λ_k = Fx(k)ᵀq + fx(k)ᵀλ_{k+1} (eq. 6);
    stationarity ``Fu(k)ᵀq + fu(k)ᵀλ_{k+1}`` (eq. 7) relative to the largest ``‖Fu(k)ᵀq‖``;
    costate: ``λ_k`` against FDDP's value gradients ``V_x``.
    """
    xs, us = ep.xs, ep.us  # type: ignore[attr-defined]
    K = us.shape[0]
    states = np.vstack((xs, ep.x_end))  # type: ignore[attr-defined]
    dyn = max(np.abs(model.f(states[k], us[k]) - states[k + 1]).max() for k in range(K))
    lam = np.empty((K + 1, model.n))
    lam[K] = terminal_weight * model.Fx(states[K], np.zeros(model.m)).T @ q
    stat = np.empty(K)
    scale = 0.0
    for k in range(K - 1, -1, -1):
        fx, fu, Fx, Fu = model.jacobians(xs[k], us[k])
        stat[k] = np.linalg.norm(Fu.T @ q + fu.T @ lam[k + 1])
        scale = max(scale, float(np.linalg.norm(Fu.T @ q)))
        lam[k] = Fx.T @ q + fx.T @ lam[k + 1]
    costate = np.abs(lam - ep.Vx).max() / np.abs(lam).max()  # type: ignore[attr-defined]
    return float(dyn), float(stat.max() / scale), float(costate)


@pytest.mark.parametrize('key', sorted(ROBOTS))
def test_crocoddyl_optima_satisfy_the_models_pmp(key: str) -> None:
    model = make(key)
    rng = np.random.default_rng(11)
    q = true_weights(model, rng)
    for terminal_weight in (1.0, 0.0):
        ep = plan_episode(model, q, random_start(model, rng), 100,
                          terminal_weight=terminal_weight)
        assert ep.converged
        assert ep.xs.shape == (100, model.n) and ep.us.shape == (100, model.m)
        dyn, stat, costate = pmp_residuals(model, q, ep, terminal_weight)
        assert dyn < 1e-12, dyn  # the same discrete dynamics
        # measured (FDDP th_stop 1e-22): arms stationarity ≤ 2e-11, costate ≤ 1e-11; the
        # light double pendulum (‖M⁻¹‖ ~ 3e3) stalls at 2.5e-6 and 3e-9 even after 1000
        # iterations: that is FDDP's tolerance there
        pendulum = key == 'double_pendulum'
        assert stat < (1e-5 if pendulum else 1e-9), stat
        assert costate < (1e-7 if pendulum else 1e-9), costate


def identify(model: URDFModel, q: np.ndarray, episodes: int, seed: int,
             steps: int = 60) -> tuple[list[float], int, int]:
    """Relative errors of every published estimate, identifications, certified ones."""
    rng = np.random.default_rng(seed)
    known = 2 * model.nv  # tau:<first joint>^2
    errors, certified = [], 0
    for _ in range(episodes):
        ep = plan_episode(model, q, random_start(model, rng), steps)
        est = SIOC(model, Normalization(index=known, value=float(q[known])), method='rows')
        for rec in batch(est, ep.xs, ep.us):
            if rec.identified:
                assert rec.weights is not None
                errors.append(float(np.linalg.norm(rec.weights - q) / np.linalg.norm(q)))
                certified += rec.certified
                assert rec.steps_in_cycle <= 4  # ⌈(N - 2m)/m⌉ + 1 new pairs per cycle
    return errors, len(errors), certified


def test_identifies_the_double_pendulum_from_crocoddyl_data() -> None:
    model = make('double_pendulum')
    q = true_weights(model, np.random.default_rng(21))
    errors, ids, certified = identify(model, q, episodes=3, seed=22)
    # measured over 5 seeds: 19-37 identifications, 79-95 % certified
    assert ids >= 10 and certified >= ids // 2, (ids, certified)
    assert max(errors) < 1e-6, max(errors)  # measured ≤ 1e-7


@pytest.mark.parametrize(('key', 'episodes', 'min_ids'), [('ur5', 2, 10), ('xarm7', 3, 4)])
def test_identifies_an_arm_with_its_end_effector_term(key: str, episodes: int,
                                                      min_ids: int) -> None:
    # measured over 5 seeds: ur5 22-30 identifications in 2 episodes (50-70 % certified),
    # xarm7 6-14 in 3 (its light wrist, ‖M⁻¹‖ ~ 7e3, leaves most dimension-1 cycles above
    # max_error = 1e-6, rightly: their errors reach 4e-6); errors of the published ≤ 4e-7
    model = make(key)
    q = true_weights(model, np.random.default_rng(31))
    errors, ids, certified = identify(model, q, episodes=episodes, seed=32)
    assert ids >= min_ids and certified >= min_ids // 4, (ids, certified)
    assert max(errors) < 1e-6, max(errors)


# ---------------------------------------------------------------------------- refusals
URDF_TEMPLATE = """<?xml version="1.0"?>
<robot name="tiny">
  <link name="base"/>
  <link name="arm">
    <inertial><mass value="1.0"/><origin xyz="0 0 0.5"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="wheel" type="{kind}">
    <parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="5"/>
  </joint>
</robot>
"""


def test_a_continuous_joint_is_refused_naming_it(tmp_path: Path) -> None:
    path = tmp_path / 'tiny.urdf'
    path.write_text(URDF_TEMPLATE.format(kind='continuous'))
    with pytest.raises(ModelError, match=r"joint 'wheel' .*2 configuration but 1 velocity"):
        URDFModel(path, DT)
    path.write_text(URDF_TEMPLATE.format(kind='revolute'))  # the same robot, revolute: fine
    model = URDFModel(path, DT)
    assert (model.n, model.m, model.joints) == (2, 1, ['wheel'])


def test_missing_or_bad_urdf_and_bad_arguments(tmp_path: Path) -> None:
    missing = tmp_path / 'nope.urdf'
    with pytest.raises(ModelError, match=r"URDF file '.*nope\.urdf' not found"):
        URDFModel(missing, DT)
    bad = tmp_path / 'bad.urdf'
    bad.write_text('<robot name="x"><link name="a"></robot>')
    with pytest.raises(ModelError, match=r"URDF file '.*bad\.urdf' cannot be read"):
        URDFModel(bad, DT)
    good = example_urdf('double_pendulum')
    with pytest.raises(ModelError, match='dt must be a positive number'):
        URDFModel(good, 0.0)
    with pytest.raises(ModelError, match="unknown integrator 'rk4'"):
        URDFModel(good, DT, integrator='rk4')
    with pytest.raises(ModelError, match=r'q_ref must have 2 values \(one per joint, nv=2\)'):
        URDFModel(good, DT, q_ref=[0.0, 0.0, 0.0])
    with pytest.raises(ModelError, match="no frame 'hand'; frames: .*link2"):
        URDFModel(good, DT, frame='hand', target=[0, 0, 0])
    with pytest.raises(ModelError, match='needs both frame and target'):
        URDFModel(good, DT, frame='link2')
    with pytest.raises(ModelError, match=r'target must have 3 values'):
        URDFModel(good, DT, frame='link2', target=[0.0, 1.0])
    with pytest.raises(ModelError, match=r'n=5 does not match the URDF double_pendulum\.urdf: n=4'):
        urdf_model(good, DT, n=5)
    with pytest.raises(ModelError, match=r'm=3 does not match .*m=2'):
        urdf_model(good, DT, n=4, m=3)
    assert urdf_model(good, DT, n=4, m=2).n_f == 6


def test_without_pinocchio_sioc_core_works_and_urdf_says_what_to_install() -> None:
    code = textwrap.dedent(f"""
        import sys
        sys.modules['pinocchio'] = None  # import pinocchio raises ImportError
        import numpy as np
        import sioc_core, sioc_core.problem, sioc_core.robots
        from sioc_core.paper import config_path
        est = sioc_core.problem.load_problem(config_path('sim1')).estimator()
        est.update(np.ones(3), np.ones(2))
        try:
            sioc_core.robots.URDFModel({str(example_urdf('ur5'))!r}, 0.01)
        except sioc_core.ModelError as exc:
            print(exc)
    """)
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True, timeout=60).stdout
    assert "pip install 'sioc_ros[robots]'" in out and 'scripts/setup.sh' in out
    assert "'pinocchio'" in out


# ---------------------------------------------------------------------------- problem files
def problem_text(urdf: str, extra: str = '') -> str:
    return ('/**:\n  ros__parameters:\n'
            f'    system: {{urdf: "{urdf}", dt: 0.01{extra}}}\n'
            '    features: {kind: joint_quadratic, frame: tool0, target: [0.4, 0.2, 0.5]}\n'
            '    normalization: {index: 12, value: 0.05}\n')


def test_a_urdf_problem_file_identifies_from_crocoddyl_data(tmp_path: Path) -> None:
    from sioc_core.problem import load_problem

    path = tmp_path / 'ur5.yaml'
    path.write_text(problem_text(str(example_urdf('ur5')), ', n: 12, m: 6, integrator: euler'))
    problem = load_problem(path)
    model = problem.model
    assert isinstance(model, URDFModel)
    assert (model.n, model.m, model.n_f, model.frame) == (12, 6, 19, 'tool0')
    np.testing.assert_array_equal(model.target, [0.4, 0.2, 0.5])
    rng = np.random.default_rng(41)
    q = true_weights(model, rng)
    q[12] = 0.05  # the known element of the file
    ep = plan_episode(model, q, random_start(model, rng), 60)
    recs = batch(problem.estimator(), ep.xs, ep.us)
    errors = [np.linalg.norm(r.weights - q) / np.linalg.norm(q) for r in recs if r.identified]
    assert len(errors) >= 5 and max(errors) < 1e-6, errors


@pytest.mark.parametrize(('extra', 'features', 'key', 'needle'), [
    (', n: 10', None, 'system.n', r'10 does not match .*ur5_robot\.urdf: 12'),
    (', m: 7', None, 'system.m', r'7 does not match .*: 6 \(nv, u = tau'),
    (', A: [1.0]', None, 'system.A', 'give either system.urdf'),
    (', integrator: rk4', None, 'system.integrator', "unknown value 'rk4'"),
    (', dt: -1.0', None, 'system.dt', 'must be > 0'),
    ('', '{kind: diagonal}', 'features.kind', "'diagonal' is for a linear system"),
    ('', '{q_ref: [0.0, 1.0]}', 'features.q_ref', r'expected 6 values \(one per joint'),
    ('', '{frame: hand, target: [0, 0, 0]}', 'features.frame', "no frame 'hand'; frames:"),
    ('', '{frame: tool0}', 'features.target', r'missing \(features.frame is given\)'),
    ('', '{frame: tool0, target: [1.0]}', 'features.target', 'expected 3 values'),
])
def test_bad_urdf_problem_keys_are_named(tmp_path: Path, extra: str, features: str | None,
                                         key: str, needle: str) -> None:
    from sioc_core.errors import ConfigError
    from sioc_core.problem import load_problem

    text = problem_text(str(example_urdf('ur5')), extra).replace(', dt: 0.01, dt: -1.0',
                                                                 ', dt: -1.0')
    if features is not None:
        lines = text.splitlines()
        lines[3] = f'    features: {features}'
        text = '\n'.join(lines) + '\n'
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    with pytest.raises(ConfigError, match=needle) as info:
        load_problem(path)
    assert info.value.key == key


def test_urdf_keys_without_a_urdf_are_refused() -> None:
    from sioc_core.errors import ConfigError
    from sioc_core.problem import problem_from_params

    base = {'system.n': 1, 'system.m': 1, 'system.A': [0.5], 'system.B': [1.0],
            'normalization.index': 0}
    for key, value in [('system.dt', 0.01), ('features.frame', 'tool0'),
                       ('features.kind', 'joint_quadratic')]:
        with pytest.raises(ConfigError) as info:
            problem_from_params({**base, key: value})
        assert info.value.key == key
    assert problem_from_params(base).model.n_f == 2  # features.kind defaults to diagonal


def test_cli_exits_2_naming_the_key_or_the_file(tmp_path: Path) -> None:
    data = tmp_path / 'data.csv'
    data.write_text('k,x1,x2,u1\n0,0,0,0\n')
    cases = [
        (str(tmp_path / 'missing.urdf'), "system.urdf: URDF file '.*missing.urdf' not found"),
        (str(tmp_path / 'bad.urdf'), "system.urdf: URDF file '.*bad.urdf' cannot be read"),
    ]
    (tmp_path / 'bad.urdf').write_text('<robot name="x"><link name="a"></robot>')
    for urdf, needle in cases:
        path = tmp_path / 'p.yaml'
        path.write_text(problem_text(urdf))
        proc = subprocess.run([sys.executable, '-m', 'sioc_ros.cli', 'estimate', str(path),
                               '--data', str(data)], capture_output=True, text=True,
                              timeout=60, check=False)
        assert proc.returncode == 2, proc.stderr
        assert 'Traceback' not in proc.stderr
        assert re.search(needle, proc.stderr), proc.stderr
    path.write_text(problem_text(str(tmp_path / 'missing.urdf')).replace('urdf: ', 'urdff: '))
    proc = subprocess.run([sys.executable, '-m', 'sioc_ros.cli', 'estimate', str(path),
                           '--data', str(data)], capture_output=True, text=True, timeout=60,
                          check=False)
    assert proc.returncode == 2 and 'system.urdff: unknown key' in proc.stderr


# ---------------------------------------------------------------------------- portable names
ROOT = Path(__file__).resolve().parents[3]


def test_example_robot_data_names_resolve_and_bad_names_are_named(tmp_path: Path) -> None:
    from sioc_core.errors import ConfigError
    from sioc_core.problem import load_problem
    from sioc_core.robots import resolve_urdf

    assert resolve_urdf('example-robot-data:ur5') == example_urdf('ur5')
    assert resolve_urdf('some/robot.urdf') == Path('some/robot.urdf')
    model = URDFModel('example-robot-data:double_pendulum', DT)
    assert model.urdf == example_urdf('double_pendulum') and model.nv == 2
    path = tmp_path / 'p.yaml'
    path.write_text(problem_text('example-robot-data:ur5'))
    problem = load_problem(path)
    assert isinstance(problem.model, URDFModel)
    assert problem.model.urdf == example_urdf('ur5') and problem.model.n_f == 19
    path.write_text(problem_text('example-robot-data:ur6'))
    with pytest.raises(ConfigError, match="example-robot-data has no robot 'ur6'; known: .*ur5"
                       ) as info:
        load_problem(path)
    assert info.value.key == 'system.urdf'


def test_a_relative_urdf_is_relative_to_the_problem_file(tmp_path: Path) -> None:
    """From another working directory, a relative system.urdf is found beside the file."""
    robot = tmp_path / 'robots' / 'arm'
    robot.mkdir(parents=True)
    (robot / 'ur5.urdf').write_text(example_urdf('ur5').read_text())
    config = tmp_path / 'configs' / 'ur5.yaml'
    config.parent.mkdir()
    config.write_text(problem_text('../robots/arm/ur5.urdf'))
    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir()
    code = ('from sioc_core.problem import load_problem; import sys; '
            'm = load_problem(sys.argv[1]).model; print(m.urdf, m.n, m.n_f)')
    out = subprocess.run([sys.executable, '-c', code, str(config.relative_to(tmp_path))],
                         cwd=tmp_path, capture_output=True, text=True, check=True,
                         timeout=60).stdout.split()
    assert Path(out[0]).resolve() == (robot / 'ur5.urdf').resolve() and out[1:] == ['12', '19']
    proc = subprocess.run([sys.executable, '-c', code, str(config)], cwd=elsewhere,
                          capture_output=True, text=True, check=True, timeout=60)
    assert Path(proc.stdout.split()[0]).resolve() == (robot / 'ur5.urdf').resolve()
    config.write_text(problem_text('nothere/ur5.urdf'))  # the error names the resolved file
    proc = subprocess.run([sys.executable, '-m', 'sioc_ros.cli', 'simulate', str(config),
                           '--out', 'x.csv'], cwd=elsewhere, capture_output=True, text=True,
                          check=False, timeout=60)
    assert proc.returncode == 2 and 'Traceback' not in proc.stderr
    assert f"system.urdf: URDF file '{config.parent / 'nothere' / 'ur5.urdf'}' not found" \
        in proc.stderr, proc.stderr


# ---------------------------------------------------------------------------- sioc simulate
@pytest.mark.parametrize('name', ['ur5', 'double_pendulum'])
def test_simulate_on_a_shipped_urdf_problem_is_an_fddp_episode(tmp_path: Path,
                                                               name: str) -> None:
    """``sioc simulate config/NAME.yaml`` from any directory: Crocoddyl's optimum, estimable."""
    from sioc_core.data import read_csv
    from sioc_core.problem import load_problem

    config = ROOT / 'config' / f'{name}.yaml'
    proc = subprocess.run([sys.executable, '-m', 'sioc_ros.cli', 'simulate', str(config),
                           '--out', 'episode.csv', '--steps', '40'], cwd=tmp_path,
                          capture_output=True, text=True, check=False, timeout=120)
    assert proc.returncode == 0, proc.stderr
    problem = load_problem(config)
    model, demo = problem.model, problem.demo()
    assert isinstance(model, URDFModel) and model.urdf == example_urdf(name)
    steps, xs, us = read_csv(tmp_path / 'episode.csv', model.n, model.m)
    assert xs.shape == (40, model.n) and list(steps) == list(range(40))
    ep = plan_episode(model, demo.q_true, demo.x0, 40)
    np.testing.assert_allclose(xs, ep.xs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(us, ep.us, rtol=0, atol=1e-12)
    dyn, stat, _ = pmp_residuals(model, demo.q_true, ep)
    assert dyn < 1e-12 and stat < (1e-5 if name == 'double_pendulum' else 1e-9), (dyn, stat)
    est = subprocess.run([sys.executable, '-m', 'sioc_ros.cli', 'estimate', str(config),
                          '--data', 'episode.csv'], cwd=tmp_path, capture_output=True,
                         text=True, check=True, timeout=120).stdout
    import json

    found = [json.loads(line) for line in est.splitlines()]
    errors = [np.linalg.norm(np.array(r['weights']) - demo.q_true)
              / np.linalg.norm(demo.q_true) for r in found if r['identified']]
    # measured: ur5 12 identifications in 40 pairs, errors ≤ 8.5e-9; the pendulum 7, ≤ 1.3e-8
    assert len(errors) >= 3 and max(errors) < 1e-6, errors


# ---------------------------------------------------------------------------- the certificate
@pytest.mark.parametrize('key', sorted(ROBOTS))
def test_condition_bounds_hold_and_the_certificate_shortcut_changes_no_verdict(key: str) -> None:
    """Theorem 1's rank checks skip their SVDs on a URDF model with the same verdicts."""
    from types import SimpleNamespace

    from sioc_core.certificate import SHORTCUT_MARGIN, Theorem1Monitor

    model = make(key)
    rng = np.random.default_rng(51)
    q = true_weights(model, rng)
    known = 2 * model.nv
    xs, us = [], []
    for _ in range(3):
        ep = plan_episode(model, q, random_start(model, rng), 40)
        xs.append(ep.xs)
        us.append(ep.us)
    # the bounds are upper bounds of the condition numbers (SVD), on the data and off it
    shortcut = 0
    for x, u in [*zip(np.vstack(xs), np.vstack(us), strict=True),
                 *((random_start(model, rng), rng.normal(size=model.m)) for _ in range(20))]:
        Mt, S = model.stage_rows(x, u)
        cond_fx, cond_fu = model.condition_bounds(x, Mt, S)
        assert cond_fx >= np.linalg.cond(model.fx(x, u)) * (1 - 1e-12)
        assert cond_fu >= np.linalg.cond(model.fu(x, u)) * (1 - 1e-12)
        shortcut += max(cond_fx, cond_fu) < SHORTCUT_MARGIN / 1e-8
    assert shortcut >= 0.9 * (len(np.vstack(xs)) + 20), shortcut  # the SVDs are skipped
    for rank_tol in (1e-8, 1e-3):
        records = []
        for general in (False, True):
            est = SIOC(model, Normalization(index=known, value=float(q[known])))
            est.certificate_rule = replace_rank_tol(est.certificate_rule, rank_tol)
            # the general path: a monitor that sees only n and m (no model structure)
            plain = SimpleNamespace(n=model.n, m=model.m)
            est.theorem1 = Theorem1Monitor(plain if general else model, rank_tol)  # type: ignore[arg-type]
            run = []
            for x_ep, u_ep in zip(xs, us, strict=True):
                est.break_sequence()
                for rec in batch(est, x_ep, u_ep):
                    run.append((rec.dim, rec.identified, rec.certified, rec.reason,
                                est.theorem1.violations))
            records.append(run)
        assert records[0] == records[1]
        assert any(r[2] for r in records[0]) or rank_tol > 1e-8


def replace_rank_tol(rule, rank_tol):
    from dataclasses import replace

    return replace(rule, rank_tol=rank_tol)
