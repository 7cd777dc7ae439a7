"""The model family xdd = f(x, v) + g(x, v) u (AffineModel): partials, eq. (9) as a member,
validation, TOML in and out, and load_model for a model class of one's own."""

import math
import pickle

import numpy as np
import pytest

from conftest import RK4Plant, family_members
from test_models import FIRST, SECOND, central
from fpt_controller import (
    TERMS, AdaptiveTracker, AffineModel, HorizonProblem, SecondOrderModel, load_model,
    model_derivatives, preset, solve_horizon,
)

MEMBERS = family_members()
RNG = np.random.default_rng(11)
POINTS = [(0.0, 0.0, 0.0), (0.3, -1.2, 40.0), (-1.7, 2.5, -120.0), (1.1, 0.004, 3.0)]
NAMES = ["f", "f_x", "f_xd", "f_u", "f_xx", "f_xxd", "f_xu", "f_xdxd", "f_xdu", "f_uu"]


@pytest.mark.parametrize("name", sorted(MEMBERS))
@pytest.mark.parametrize("point", POINTS)
def test_partials_match_central_differences(name, point):
    model = MEMBERS[name]
    for partial, var in FIRST.items():
        np.testing.assert_allclose(getattr(model, partial)(*point), central(model.f, point, var),
                                   rtol=1e-7, atol=1e-6, err_msg=partial)
    for partial, (first, var) in SECOND.items():
        np.testing.assert_allclose(getattr(model, partial)(*point),
                                   central(getattr(model, first), point, var),
                                   rtol=1e-7, atol=1e-5, err_msg=partial)


@pytest.mark.parametrize("name", sorted(MEMBERS))
def test_derivatives_bundle_equals_the_methods_and_floats_stay_floats(name):
    model = MEMBERS[name]
    x, xd, u = RNG.normal(size=(3, 7)) * [[1.0], [2.0], [100.0]]
    for value, meth in zip(model_derivatives(model, x, xd, u), NAMES):
        np.testing.assert_array_equal(value, np.broadcast_to(getattr(model, meth)(x, xd, u), x.shape))
    assert isinstance(model.f(0.1, 0.2, 3.0), float) and isinstance(model.inverse(0.1, 0.2, 3.0), float)
    assert model.f(0.1, 0.2, 3.0) == model.f(np.array([0.1]), np.array([0.2]), np.array([3.0]))[0]
    assert isinstance(model, SecondOrderModel)


@pytest.mark.parametrize("name", sorted(MEMBERS))
def test_inverse_dynamics_round_trip(name):
    model = MEMBERS[name]
    x, xd, xdd = RNG.uniform(-1.5, 1.5, size=(3, 20)) * [[1.0], [3.0], [50.0]]
    u = model.inverse(x, xd, xdd)
    np.testing.assert_allclose(model.f(x, xd, u), xdd, rtol=1e-12, atol=1e-10)


def test_van_der_pol_is_the_member_of_eq_9():
    vdp = preset("approx")
    m = vdp.m
    affine = vdp.as_affine()
    assert affine is vdp.as_affine()                      # computed once per model
    assert dict(affine.f_terms) == {"x": -vdp.k / m, "v": vdp.b * vdp.d / m,
                                    "x^3": -vdp.c / m, "x^2*v": -vdp.b / m}
    assert dict(affine.g_terms) == {"1": vdp.e / m}
    x, xd, u = RNG.normal(size=(3, 200)) * [[1.5], [4.0], [100.0]]
    # the same function up to round-off, relative to the size of the terms (the
    # damping b (x^2 - d) xd is expanded, which cancels near x^2 = d)
    scale = {"f": (vdp.k * abs(x) + vdp.b * (x * x + vdp.d) * abs(xd) + vdp.c * abs(x) ** 3
                   + vdp.e * abs(u)) / m,
             "f_xd": vdp.b * (x * x + vdp.d) / m}
    for meth in NAMES:
        want = getattr(vdp, meth)(x, xd, u)
        got = getattr(affine, meth)(x, xd, u)
        tol = 1e-12 * scale.get(meth, np.abs(want))
        assert np.all(np.abs(got - want) <= tol), meth
    xdd = RNG.normal(size=200) * 50
    np.testing.assert_allclose(affine.inverse(x, xd, xdd), vdp.inverse(x, xd, xdd), rtol=1e-12,
                               atol=1e-12 * np.max(np.abs(vdp.inverse(x, xd, xdd))))


def test_terms_are_the_cores_terms():
    """One list of terms: the core's layout table, whose header the C is built with."""
    from fpt_controller import core

    assert core.TERMS == TERMS and len(set(TERMS)) == 13
    assert f"FPTC_N_TERM = {len(TERMS)}" in core.LAYOUT.header()


# ---------------------------------------------------------------------- validation
@pytest.mark.parametrize("kwargs, match", [
    ({"f_terms": {"x^4": 1.0}, "g_terms": {"1": 1.0}},
     r"unknown term 'x\^4' in f; the known terms are 1, x, v, x\^2, x\*v, v\^2, x\^3, x\^2\*v, "
     r"x\*v\^2, v\^3, sin\(x\), cos\(x\), tanh\(v/eps\)"),
    ({"f_terms": {}, "g_terms": {"x2v": 1.0}}, r"unknown term 'x2v' in g"),
    ({"f_terms": {"x": math.nan}, "g_terms": {"1": 1.0}}, r"coefficient of 'x' in f must be finite"),
    ({"f_terms": {}, "g_terms": {"1": math.inf}}, r"coefficient of '1' in g must be finite"),
    ({"f_terms": {"x": "1"}, "g_terms": {"1": 1.0}}, r"coefficient of 'x' in f must be a real number"),
    ({"f_terms": {"x": True}, "g_terms": {"1": 1.0}}, r"coefficient of 'x' in f must be a real number"),
    ({"f_terms": [1.0], "g_terms": {"1": 1.0}}, r"f must be a mapping"),
    ({"f_terms": {}, "g_terms": {}}, r"g is identically zero"),
    ({"f_terms": {}, "g_terms": {"1": 0.0, "x": 0.0}}, r"g is identically zero"),
    ({"f_terms": {}, "g_terms": {"1": 1.0, "x": 0.5}}, r"g depends on x: declare x_range"),
    ({"f_terms": {}, "g_terms": {"1": 1.0, "tanh(v/eps)": 0.5}, "x_range": (-1, 1)},
     r"g depends on v: declare v_range"),
    ({"f_terms": {}, "g_terms": {"1": 1.0}, "eps": 0.0}, r"eps must be > 0"),
    ({"f_terms": {}, "g_terms": {"1": 1.0}, "eps": -0.01}, r"eps must be > 0"),
    ({"f_terms": {}, "g_terms": {"1": 1.0}, "x_range": (1.0, -1.0)}, r"x_range must have lo < hi"),
    ({"f_terms": {}, "g_terms": {"1": 1.0}, "v_range": (0.0, math.inf)}, r"v_range\[1\] must be finite"),
    ({"f_terms": {}, "g_terms": {"1": 1.0}, "x_range": 3.0}, r"x_range must be a pair"),
    ({"f_terms": {}, "g_terms": {"1": 1.0}, "units": {"t": "s"}}, r"units must map"),
    ({"f_terms": {}, "g_terms": {"1": 1.0}, "name": 3}, r"name must be a str"),
])
def test_bad_models_are_refused_with_a_reason(kwargs, match):
    with pytest.raises(ValueError, match=match):
        AffineModel(**kwargs)


@pytest.mark.parametrize("g, ranges, where", [
    ({"1": 1.0, "x": 1.0}, {"x_range": (-2.0, 2.0)}, (-1.0, None)),             # zero at x = -1
    ({"1": 0.5, "x^2": -2.0}, {"x_range": (-1.0, 1.0)}, (-0.5, None)),         # at x = -0.5, 0.5
    ({"cos(x)": 1.0}, {"x_range": (0.0, 3.0)}, (math.pi / 2, None)),            # at pi/2
    ({"x": 1.0}, {"x_range": (0.0, 1.0)}, (0.0, None)),                        # zero at the edge
    ({"1": 1.0, "x*v": -1.0}, {"x_range": (0.5, 2.0), "v_range": (0.0, 1.5)}, (None, None)),
    ({"1": 0.2, "tanh(v/eps)": 0.5}, {"v_range": (-1.0, 1.0)}, (None, -0.0081)),  # tanh(v/eps) = -0.4
])
def test_a_g_that_vanishes_in_the_operating_range_is_refused_saying_where(g, ranges, where):
    with pytest.raises(ValueError, match="g vanishes or changes sign in the declared operating "
                                         r"range.*the inverse dynamics u = \(xdd - f\)/g are undefined"
                       ) as info:
        AffineModel({}, g, **ranges)
    message = str(info.value)
    x = float(message.split("at x = ")[1].split(",")[0])
    v = float(message.split(", v = ")[1].split(")")[0])
    if where[0] is not None:
        assert abs(x - where[0]) < 0.02, message
    if where[1] is not None:
        assert abs(v - where[1]) < 0.01, message


def test_g_that_keeps_its_sign_is_accepted_outside_the_range_too():
    model = AffineModel({}, {"1": 1.0, "x": 1.0}, x_range=(-0.5, 3.0))
    assert model.f_u(0.0, 0.0, 0.0) == 1.0
    assert model.f_u(-2.0, 0.0, 0.0) == -1.0          # the range is what is checked, not enforced
    AffineModel({}, {"1": -2.0, "x^2": -1.0}, x_range=(-3.0, 3.0))   # negative all along is fine


# -------------------------------------------------------------------------- TOML
EXAMPLE = '''
[model]
name = "duffing"
eps = 0.01            # only for tanh(v/eps)
x_range = [-2.0, 2.0]
v_range = [-20.0, 20.0]
[model.f]             # xdd = f(x, v) + g(x, v) u, f = sum of coefficient * term
x = -100.0
v = -0.4
"x^3" = -5.0
[model.g]
"1" = 2.0
'''


def test_the_documented_example_reads():
    model = AffineModel.from_toml(EXAMPLE)
    assert model == MEMBERS["duffing"]
    assert model.name == "duffing" and model.x_range == (-2.0, 2.0) and model.v_range == (-20.0, 20.0)
    assert model.f(1.0, 0.0, 1.0) == -105.0 + 2.0


@pytest.mark.parametrize("name", sorted(MEMBERS))
def test_toml_and_dict_round_trip_exactly(name, tmp_path):
    model = MEMBERS[name]
    text = model.to_toml()
    back = AffineModel.from_toml(text)
    assert back == model and back.to_toml() == text and hash(back) == hash(model)
    assert AffineModel.from_dict(model.to_dict()) == model
    assert pickle.loads(pickle.dumps(model)) == model
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    assert AffineModel.from_toml(path) == model == AffineModel.from_toml(str(path))


def test_awkward_floats_and_units_round_trip():
    model = AffineModel({"x": 0.1 + 0.2, "v": -1e-300, "x^3": 5e-324, "cos(x)": 1e16},
                        {"1": 1.0 / 3.0}, eps=1e-5, name='a "quoted" name', x_range=(-1e-3, 7.0),
                        units={"x": "rad", "u": "N m"})
    back = AffineModel.from_toml(model.to_toml())
    assert back == model
    assert all(back.f_terms[t] == model.f_terms[t] for t in model.f_terms)
    assert dict(back.units) == {"x": "rad", "u": "N m"}
    assert list(AffineModel({"x^3": 1.0, "1": 2.0}, {"1": 1.0}).f_terms) == ["1", "x^3"]  # TERMS order


@pytest.mark.parametrize("text, match", [
    (EXAMPLE.replace('"x^3" = -5.0', '"x^2 v" = -5.0'),
     r"plant.toml: \[model\]: unknown term 'x\^2 v' in f; the known terms are 1, x"),
    (EXAMPLE.replace('"1" = 2.0', '"1" = nan'), r"plant.toml: .*coefficient of '1' in g must be finite"),
    (EXAMPLE.replace("[model.g]", "[model.h]"), r"plant.toml: \[model\]: unknown model key 'h'"),
    (EXAMPLE.replace('[model.g]\n"1" = 2.0\n', ""), r"plant.toml: \[model\]: the model needs a table g"),
    ("[model\n", r"plant.toml: invalid TOML"),
    ("[plant]\nx = 1\n", r"plant.toml: the file must hold one table \[model\]"),
    (None, r"plant.toml: cannot read the model file"),
])
def test_errors_in_files_name_the_file_and_the_term(tmp_path, text, match):
    path = tmp_path / "plant.toml"
    if text is not None:
        path.write_text(text)
    with pytest.raises(ValueError, match=match):
        AffineModel.from_toml(path)


def test_errors_in_text_say_so():
    with pytest.raises(ValueError, match=r"<text>: \[model\]: g vanishes"):
        AffineModel.from_toml('[model]\nx_range = [-1.0, 1.0]\n[model.g]\n"x" = 1.0\n')


# -------------------------------------------------------------------- load_model
class UserDuffing:
    """A model class of one's own: Duffing written out, with a settable stiffness."""

    def __init__(self, k=20.0, m=1.5):
        self.k, self.m = k, m

    def f(self, x, xd, u): return (u - 0.4 * xd - self.k * x - 3.0 * x ** 3) / self.m
    def f_x(self, x, xd, u): return (-self.k - 9.0 * x ** 2) / self.m
    def f_xd(self, x, xd, u): return -0.4 / self.m + 0 * x
    def f_u(self, x, xd, u): return 1 / self.m + 0 * x
    def f_xx(self, x, xd, u): return -18.0 * x / self.m
    def f_xxd(self, x, xd, u): return 0 * x
    def f_xu(self, x, xd, u): return 0 * x
    def f_xdxd(self, x, xd, u): return 0 * x
    def f_xdu(self, x, xd, u): return 0 * x
    def f_uu(self, x, xd, u): return 0 * x
    def inverse(self, x, xd, xdd): return self.m * xdd + 0.4 * xd + self.k * x + 3.0 * x ** 3


class NoPartials:
    def __init__(self):
        pass

    def f(self, x, xd, u): return u

    def inverse(self, x, xd, xdd): return xdd


def make_user_duffing():
    return UserDuffing(k=7.0)


def test_load_model_instantiates_a_class_of_ones_own():
    model = load_model(f"{__name__}:UserDuffing")
    assert isinstance(model, UserDuffing) and model.k == 20.0
    model = load_model(f"{__name__}:UserDuffing", {"k": 30.0, "m": 2.0})
    assert (model.k, model.m) == (30.0, 2.0)
    assert load_model(f"{__name__}:make_user_duffing").k == 7.0          # a factory works too
    # it runs on the numpy reference path of both solvers
    problem = HorizonProblem(model, G=6)
    for solver in ("fpt", "newton"):
        r = solve_horizon(problem, 0.0, 0.001, np.linspace(0.0, 0.01, 6), solver=solver)
        assert r.backend == "numpy" and r.success
    with pytest.raises(ValueError, match="backend='c' needs an AffineModel or VanDerPol model"):
        solve_horizon(problem, 0.0, 0.0, np.zeros(6), backend="c")


@pytest.mark.parametrize("spec, kwargs, match", [
    ("UserDuffing", None, r"must be 'module:Class'"),
    (":UserDuffing", None, r"must be 'module:Class'"),
    ("no_such_module_xyz:Model", None, r"cannot import 'no_such_module_xyz'"),
    (f"{__name__}:NoSuchClass", None, r"has no attribute 'NoSuchClass'"),
    (f"{__name__}:UserDuffing", {"stiffness": 1.0}, r"cannot instantiate it with \{'stiffness': 1.0\}"),
    (f"{__name__}:NoPartials", None, r"is not a SecondOrderModel: it lacks f_x, f_xd, f_u, f_xx, "
                                     r"f_xxd, f_xu, f_xdxd, f_xdu, f_uu"),
    (f"{__name__}:NAMES", None, r"is not a SecondOrderModel: it lacks f, f_x"),
])
def test_load_model_errors_name_what_is_wrong(spec, kwargs, match):
    with pytest.raises(ValueError, match=match):
        load_model(spec, kwargs)


# ----------------------------------------------------------------------- tracker
def test_tracker_works_with_a_gain_that_depends_on_the_state():
    """Approximate model and plant both with g(x) = g0 + g2 x^2 (different numbers): the
    inverse dynamics use the state-dependent gain, and the deformation still adapts."""
    model = AffineModel({"x": -60.0, "v": 0.5, "x^3": -0.5}, {"1": 0.8, "x^2": 0.4},
                        x_range=(-3.0, 3.0))
    plant_model = AffineModel({"x": -100.0, "v": 1.0, "x^3": -0.3}, {"1": 2.0, "x^2": 0.6},
                              x_range=(-3.0, 3.0))
    tracker = AdaptiveTracker(model)
    u = tracker.step(0.0, 1.5, 0.2, 1.5, 0.2, 3.0, None)
    assert u == pytest.approx((3.0 - model.f(1.5, 0.2, 0.0)) / (0.8 + 0.4 * 1.5 ** 2), rel=1e-14)
    tracker.reset()

    def run(tracker):
        plant = RK4Plant(plant_model)
        f_prev = None
        errors = []
        for n in range(5000):
            t = n * 1e-3
            q, qd, qdd = 0.3 + 0.5 * math.sin(2 * t), math.cos(2 * t), -2 * math.sin(2 * t)
            u = tracker.step(t, plant.x, plant.v, q, qd, qdd, f_prev)
            f_prev = plant.acceleration(u)
            errors.append(q - plant.x)
            if not plant.step(u, 1e-3):
                break
        return np.array(errors)

    err = run(tracker)
    assert err.size == 5000
    assert np.abs(err[-500:]).max() < 0.01 and np.abs(err[-500:]).max() < 0.05 * np.abs(err[:500]).max()
    off = run(AdaptiveTracker(model, enabled=False))
    assert off.size < 5000 or np.abs(off[-500:]).max() > 10 * np.abs(err[-500:]).max()
