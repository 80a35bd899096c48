import numpy as np
import torch

from scp_wbc.policy.ema import EMA
from scp_wbc.policy.normalizer import LinearNormalizer


def test_normalizer_range_and_round_trip():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-3, 5, (100, 2)), np.full((100, 1), 0.2)], axis=1)
    n = LinearNormalizer({"action": 3, "proprio": 3}).fit({"action": x, "proprio": x})
    xt = torch.as_tensor(x, dtype=torch.float32)
    y = n.normalize("action", xt)
    np.testing.assert_allclose(y.min(0).values[:2], -1.0, atol=1e-6)
    np.testing.assert_allclose(y.max(0).values[:2], 1.0, atol=1e-6)
    np.testing.assert_allclose(y[:, 2], 0.0, atol=1e-4)
    torch.testing.assert_close(n.unnormalize("action", y), xt, atol=1e-5, rtol=1e-5)
    # constant action dim: any output in [-1, 1] stays within 1e-4/2 of the constant
    assert abs(float(n.unnormalize("action", torch.ones(1, 3))[0, 2]) - 0.2) < 1e-4
    # constant input dim keeps unit scale
    assert float(n.scale("proprio")[2]) == 1.0
    m = LinearNormalizer({"action": 3, "proprio": 3})
    m.load_state_dict(n.state_dict())
    torch.testing.assert_close(m.normalize("action", xt), y)


def test_normalizer_min_range_widens_narrow_columns_about_their_centre():
    rng = np.random.default_rng(1)
    x = np.stack([rng.uniform(-3, 5, 200), rng.uniform(0.98, 1.02, 200), np.full(200, 0.3)], axis=1)
    plain = LinearNormalizer({"proprio": 3}).fit({"proprio": x})
    n = LinearNormalizer({"proprio": 3}).fit({"proprio": x}, min_range={"proprio": np.array([0.5, 0.5, 0.5])})
    # the wide column is as fitted to the bit, the narrow ones map 0.5 of raw range onto [-1, 1]
    assert float(n.scale("proprio")[0]) == float(plain.scale("proprio")[0])
    assert float(n.offset("proprio")[0]) == float(plain.offset("proprio")[0])
    np.testing.assert_allclose(n.scale("proprio")[1:].numpy(), 4.0, rtol=1e-6)
    lo, hi = x[:, 1].min(), x[:, 1].max()
    y = n.normalize("proprio", torch.as_tensor(x, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(y[:, 1].min() + y[:, 1].max(), 0.0, atol=1e-5)  # centred
    np.testing.assert_allclose(y[:, 1].max() - y[:, 1].min(), (hi - lo) * 4.0, rtol=1e-4)
    np.testing.assert_allclose(y[:, 2], 0.0, atol=1e-6)  # a constant input is centred at scale 4, not 1
    # without the floor, 0.035 of turn on the narrow column moves the input by 1.75 of the range; with it 0.14
    step = torch.tensor([[0.0, 0.035, 0.0]])
    base = torch.as_tensor(x[:1], dtype=torch.float32)
    assert float((plain.normalize("proprio", base + step) - plain.normalize("proprio", base))[0, 1]) > 1.7
    np.testing.assert_allclose(float((n.normalize("proprio", base + step) - n.normalize("proprio", base))[0, 1]),
                               0.14, rtol=1e-4)


def test_ema_warmup_and_average():
    lin = torch.nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        lin.weight.fill_(1.0)
    ema = EMA(lin, power=0.75, max_decay=0.9, update_after_step=2)
    assert ema.get_decay(0) == 0.0 and ema.get_decay(2) == 0.0
    assert 0.0 < ema.get_decay(5) < ema.get_decay(50) <= 0.9
    assert ema.get_decay(10_000) == 0.9
    for value in (2.0, 3.0, 4.0):  # warm-up: copies
        with torch.no_grad():
            lin.weight.fill_(value)
        ema.step(lin)
    assert float(ema.model.weight) == 4.0
    d = ema.get_decay(ema.step_count)
    with torch.no_grad():
        lin.weight.fill_(10.0)
    ema.step(lin)
    assert abs(float(ema.model.weight) - (d * 4.0 + (1 - d) * 10.0)) < 1e-6
    assert not ema.model.weight.requires_grad
