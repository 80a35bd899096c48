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
