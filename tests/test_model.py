"""ReLUModel (torch) and the error bounds: reproducibility, exact export, targets, presets."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from _nets import vehicle_data, VEHICLE_LOW, VEHICLE_HIGH  # noqa: E402

torch = pytest.importorskip("torch")
from agents.abstraction.model.error_bound import covering_radius, error_bound, heldout_errors, net_lipschitz  # noqa: E402
from agents.abstraction.model.training import ReLUModel  # noqa: E402


def test_same_seed_same_weights_and_export_matches_torch():
    X, U, Xn = vehicle_data(300, seed=0)
    m1 = ReLUModel(3, 2, (10,), seed=3, epochs=15).fit(X, U, Xn)
    m2 = ReLUModel(3, 2, (10,), seed=3, epochs=15).fit(X, U, Xn)
    m3 = ReLUModel(3, 2, (10,), seed=4, epochs=15).fit(X, U, Xn)
    n1, n2, n3 = m1.export(), m2.export(), m3.export()
    assert all(np.array_equal(a, b) for a, b in zip(n1.weights, n2.weights))
    assert not np.array_equal(n1.weights[0], n3.weights[0])
    assert m1.history["train"] == m2.history["train"] and len(m1.history["train"]) == 15
    # the exported net (normalisation folded in) equals the torch net on raw inputs
    Z = np.hstack([X, U])
    mz, sz, my, sy = m1._norm
    with torch.no_grad():
        y = m1._net(torch.tensor((Z - mz) / sz)).numpy() * sy + my
    assert np.allclose(n1.forward(Z), X + y, atol=1e-10)


def test_training_learns_and_validation_history():
    X, U, Xn = vehicle_data(600, seed=1)
    Xv, Uv, Xnv = vehicle_data(300, seed=2)
    m = ReLUModel(3, 2, (16,), epochs=60, batch_size=128).fit(X, U, Xn, Xv, Uv, Xnv)
    assert len(m.history["val"]) == 60 and m.history["train"][-1] < 0.2 * m.history["train"][0]
    err = np.sqrt(np.mean((m.predict(Xv, Uv) - Xnv) ** 2, axis=0))
    step = np.sqrt(np.mean((Xnv - Xv) ** 2, axis=0))
    assert np.all(err < 0.6 * step)          # better than predicting "no motion" after 60 epochs


def test_acceleration_target_rebuilds_semi_implicit_euler():
    rng = np.random.default_rng(0)
    dt = 0.05
    X = rng.uniform(-1, 1, (800, 2))
    U = rng.uniform(-1, 1, (800, 1))
    acc = -2.0 * X[:, :1] - 0.5 * X[:, 1:] + 3.0 * U      # linear second-order system
    qd = X[:, 1:] + dt * acc
    Xn = np.hstack([X[:, :1] + dt * qd, qd])
    m = ReLUModel(2, 1, (8,), target="acceleration", dt=dt, epochs=100).fit(X, U, Xn)
    pred = m.predict(X, U)
    acc_hat = (pred[:, 1:] - X[:, 1:]) / dt
    assert np.sqrt(np.mean((acc_hat - acc) ** 2)) < 0.1 * np.sqrt(np.mean(acc ** 2))
    assert np.allclose(pred[:, :1], X[:, :1] + dt * pred[:, 1:], atol=1e-12)   # q+ = q + dt qdot+
    m2 = ReLUModel(2, 1, (8,), target="acceleration", dt=dt, epochs=100).fit_targets(X, U, acc)
    assert np.allclose(m2.export().forward(np.hstack([X, U])), pred, atol=1e-6)


def test_error_bounds():
    X, U, Xn = vehicle_data(400, seed=0)
    Xt, Ut, Xnt = vehicle_data(200, seed=5)
    net = ReLUModel(3, 2, (8,), epochs=20).fit(X, U, Xn).export()
    eb = error_bound(net, Xt, Ut, Xnt, X, U, Xn, VEHICLE_LOW, VEHICLE_HIGH)
    manual = np.abs(Xnt - net.forward(np.hstack([Xt, Ut]))).max(axis=0)
    assert np.allclose(eb["heldout_max"], manual)
    assert np.all(eb["heldout_q50"] <= eb["heldout_q99"]) and np.all(eb["heldout_q99"] <= eb["heldout_max"])
    assert np.all(eb["lipschitz"] >= eb.details["data_max"])
    with pytest.raises(ValueError, match="unknown bound"):
        eb["nope"]
    assert "lipschitz" not in heldout_errors(net, Xt, Ut, Xnt).bounds
    # where eps comes from: a transition the system clipped (a jump in the heading) is the
    # largest error of that dimension, and max_at names its (x, u)
    Xj = Xnt.copy()
    Xj[17, 2] += 5.0
    he = heldout_errors(net, Xt, Ut, Xj)
    assert np.allclose(he.details["max_at"][2], np.r_[Xt[17], Ut[17]])
    Z = np.hstack([Xt, Ut])
    worst = np.abs(Xnt - net.forward(Z)).argmax(axis=0)
    assert np.allclose(he.details["max_at"][:2], Z[worst[:2]])
    # net Lipschitz of a linear map is the row norm; covering radius of the corners of a square
    pats = net.pattern(np.hstack([X, U]))[:5]
    A, B, _ = net.affine(pats[0])
    assert np.all(net_lipschitz(net, pats[:1]) == np.linalg.norm(np.hstack([A, B]), axis=1))
    corners = np.array([[0, 0], [0, 1], [1, 0], [1, 1.0]])
    r = covering_radius(corners, [0, 0], [1, 1], n_probe=5000)
    assert 0.69 < r <= np.sqrt(0.5) + 1e-12


def test_bad_input():
    with pytest.raises(ValueError, match="preset"):
        ReLUModel(3, 2, preset="fast")
    with pytest.raises(ValueError, match="unknown training options"):
        ReLUModel(3, 2, lr_decay=1)
    with pytest.raises(ValueError, match="dt"):
        ReLUModel(2, 1, target="acceleration")
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        ReLUModel(3, 2).fit(np.zeros((5, 2)), np.zeros((5, 2)), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="NaN"):
        ReLUModel(3, 2).fit(np.full((5, 3), np.nan), np.zeros((5, 2)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="not trained"):
        ReLUModel(3, 2).export()
