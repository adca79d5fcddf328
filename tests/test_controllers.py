import numpy as np
import pytest

from policysearch.policies.controllers import LinearController, MLPController

CONTROLLERS = [
    LinearController(),
    LinearController(3, 1, bias=True),
    LinearController(5, 3, bias=True),
    LinearController(2, 2, bias=False),
    MLPController(),
    MLPController(3, 6, 2, bias=True),
    MLPController(4, 3, 1, bias=False),
]


def _random(ctrl, n, seed=0, scale=1.0):
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, scale, ctrl.n_params), rng.normal(0.0, scale, (n, ctrl.n_params)), rng.normal(size=(n, ctrl.n_inputs))


def test_parameter_counts():
    assert LinearController().n_params == 4  # the paper's cart-pole controller: a = w^T o, no bias
    assert LinearController(3, 1, bias=True).n_params == 4
    assert LinearController(5, 3, bias=True).n_params == 18
    assert MLPController().n_params == 4 * 4 + 4 + 4 + 1
    assert MLPController(3, 6, 2, bias=False).n_params == 18 + 12


def test_linear_matches_matrix_formula():
    ctrl = LinearController(5, 3, bias=True)
    p, _, obs = _random(ctrl, 7)
    w, b = p[:15].reshape(3, 5), p[15:]
    np.testing.assert_allclose(ctrl(p, obs), obs @ w.T + b, rtol=1e-13, atol=1e-13)
    no_bias = LinearController(4, 1)
    np.testing.assert_allclose(no_bias(p[:4], obs[:, :4]), obs[:, :4] @ p[:4, None], rtol=1e-13, atol=1e-14)


def test_mlp_matches_network_formula():
    ctrl = MLPController(3, 6, 2, bias=True)
    p, _, obs = _random(ctrl, 5)
    w1, b1 = p[:18].reshape(6, 3), p[18:24]
    w2, b2 = p[24:36].reshape(2, 6), p[36:38]
    expected = np.tanh(obs @ w1.T + b1) @ w2.T + b2
    np.testing.assert_allclose(ctrl(p, obs), expected, rtol=1e-12, atol=1e-13)
    # without biases
    nb = MLPController(3, 6, 2, bias=False)
    q = p[: nb.n_params]
    np.testing.assert_allclose(nb(q, obs), np.tanh(obs @ q[:18].reshape(6, 3).T) @ q[18:30].reshape(2, 6).T, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("ctrl", CONTROLLERS, ids=repr)
def test_per_row_params_and_batch_independence(ctrl):
    shared, rows, obs = _random(ctrl, 6)
    batched = ctrl(rows, obs)
    assert batched.shape == (6, ctrl.n_outputs)
    for i in range(6):
        # bit for bit: a row's action does not depend on the batch it is computed in
        np.testing.assert_array_equal(ctrl(rows[i], obs[i : i + 1])[0], batched[i])
        np.testing.assert_array_equal(ctrl(shared, obs[i : i + 1])[0], ctrl(shared, obs)[i])
    np.testing.assert_array_equal(ctrl(np.tile(shared, (6, 1)), obs), ctrl(shared, obs))


@pytest.mark.parametrize("ctrl", CONTROLLERS, ids=repr)
@pytest.mark.parametrize("per_row", [False, True])
def test_jacobian_matches_central_differences(ctrl, per_row):
    shared, rows, obs = _random(ctrl, 4, seed=3)
    params = rows if per_row else shared
    jac = ctrl.jacobian(params, obs)
    assert jac.shape == (4, ctrl.n_outputs, ctrl.n_params)
    h = 1e-6
    fd = np.empty_like(jac)
    for j in range(ctrl.n_params):
        step = np.zeros(ctrl.n_params)
        step[j] = h
        fd[:, :, j] = (ctrl(params + step, obs) - ctrl(params - step, obs)) / (2 * h)
    np.testing.assert_allclose(jac, fd, rtol=1e-7, atol=1e-8)


def test_linear_jacobian_is_exact_and_reconstructs_the_action():
    ctrl = LinearController(5, 3, bias=True)
    p, rows, obs = _random(ctrl, 8)
    jac = ctrl.jacobian(p, obs)
    np.testing.assert_allclose(np.einsum("nop,p->no", jac, p), ctrl(p, obs), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nop,np->no", ctrl.jacobian(rows, obs), rows), ctrl(rows, obs), rtol=1e-12, atol=1e-12)
    # d a_k / d W_kj = o_j, d a_k / d b_k = 1, zero elsewhere
    np.testing.assert_array_equal(jac[:, 1, 5:10], obs)
    assert np.all(jac[:, 1, :5] == 0) and np.all(jac[:, 1, 16] == 1) and np.all(jac[:, 1, 15] == 0)


def test_mlp_jacobian_saturated_units_have_no_input_gradient():
    ctrl = MLPController(2, 1, 1, bias=True)
    params = np.array([1e3, 1e3, 0.0, 2.0, 0.5])  # W1, b1, W2, b2: hidden unit saturated for obs > 0
    jac = ctrl.jacobian(params, np.array([[1.0, 1.0]]))
    np.testing.assert_allclose(jac[0, 0], [0.0, 0.0, 0.0, 1.0, 1.0], atol=1e-12)


def test_init_params_shape_and_scale():
    ctrl = MLPController(4, 10, 2)
    draws = np.array([ctrl.init_params(np.random.default_rng(s), std=2.0) for s in range(200)])
    assert draws.shape == (200, ctrl.n_params)
    assert 1.9 < draws.std() < 2.1
    np.testing.assert_array_equal(ctrl.init_params(np.random.default_rng(1)), ctrl.init_params(np.random.default_rng(1)))


@pytest.mark.parametrize("ctrl", [LinearController(), MLPController()], ids=repr)
def test_bad_shapes_raise_with_expected_shape(ctrl):
    p = np.zeros(ctrl.n_params)
    with pytest.raises(ValueError, match=r"obs must have shape \(N, 4\)"):
        ctrl(p, np.zeros(4))
    with pytest.raises(ValueError, match=r"obs must have shape \(N, 4\)"):
        ctrl(p, np.zeros((3, 5)))
    with pytest.raises(ValueError, match=rf"params must have shape \({ctrl.n_params},\)"):
        ctrl(np.zeros(ctrl.n_params + 1), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="N = 3"):
        ctrl(np.zeros((2, ctrl.n_params)), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="params must have shape"):
        ctrl.jacobian(np.zeros((3, 1, ctrl.n_params)), np.zeros((3, 4)))


@pytest.mark.parametrize(
    "factory, message",
    [
        (lambda: LinearController(0, 1), "n_inputs must be an integer >= 1"),
        (lambda: LinearController(4, 1.5), "n_outputs must be an integer >= 1"),
        (lambda: LinearController(4, 1, bias="yes"), "bias must be True or False"),
        (lambda: MLPController(4, 0, 1), "n_hidden must be an integer >= 1"),
        (lambda: MLPController(4, 4, 1, bias=1), "bias must be True or False"),
    ],
)
def test_invalid_construction(factory, message):
    with pytest.raises(ValueError, match=message):
        factory()
