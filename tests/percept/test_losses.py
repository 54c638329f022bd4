import math

import pytest
import torch

from percept.losses import baseline_loss, beta_nll_ce, nll_ce


def _example():
    k = torch.tensor([[10.0, 10.0], [150.0, 150.0]])
    shape = torch.tensor([[0, 0], [2, 2]])
    mu = torch.tensor([[12.0, 8.0], [100.0, 140.0]])
    log_var = torch.tensor([[0.0, math.log(4.0)], [math.log(400.0), math.log(25.0)]])
    logits = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [[0.0, 0.0, 2.0], [0.0, 1.0, 0.0]]])
    return k, shape, mu, log_var, logits


def _ce(z, c):
    return -z[c] + math.log(sum(math.exp(v) for v in z))


def test_nll_ce_equals_eq10_on_hand_computed_values():
    k, shape, mu, log_var, logits = _example()
    terms = [
        (10 - 12) ** 2 / 2 + 0 + _ce([1, 0, 0], 0),
        (10 - 8) ** 2 / (2 * 4) + 0.5 * math.log(4) + _ce([0, 0, 0], 0),
        (150 - 100) ** 2 / (2 * 400) + 0.5 * math.log(400) + _ce([0, 0, 2], 2),
        (150 - 140) ** 2 / (2 * 25) + 0.5 * math.log(25) + _ce([0, 1, 0], 2),
    ]
    assert nll_ce(k, shape, mu, log_var, logits).item() == pytest.approx(sum(terms) / 4, rel=1e-6)


def test_baseline_equals_eq13():
    k, shape, mu, _, logits = _example()
    alpha = 1e-3
    terms = [
        alpha * 4 + _ce([1, 0, 0], 0),
        alpha * 4 + _ce([0, 0, 0], 0),
        alpha * 2500 + _ce([0, 0, 2], 2),
        alpha * 100 + _ce([0, 1, 0], 2),
    ]
    assert baseline_loss(k, shape, mu, logits, alpha).item() == pytest.approx(sum(terms) / 4, rel=1e-6)
    with pytest.raises(ValueError, match="alpha"):
        baseline_loss(k, shape, mu, logits, 0.0)


def test_beta_nll_reduces_to_nll_at_beta_zero_and_reweights_the_mean_gradient():
    k, shape, mu, log_var, logits = _example()
    assert beta_nll_ce(k, shape, mu, log_var, logits, 0.0).item() == pytest.approx(
        nll_ce(k, shape, mu, log_var, logits).item(), rel=1e-7
    )
    # At beta = 1 the gradient on mu is that of a squared error: (mu - k) / N, whatever sigma.
    mu1 = mu.clone().requires_grad_(True)
    beta_nll_ce(k, shape, mu1, log_var, logits, 1.0).backward()
    torch.testing.assert_close(mu1.grad, (mu - k) / 4)
    with pytest.raises(ValueError, match="beta"):
        beta_nll_ce(k, shape, mu, log_var, logits, 1.5)


def test_nll_in_log_space_is_the_lognormal_nll_of_log_k_without_its_jacobian():
    k, shape, mu, log_var, logits = _example()
    terms = []
    for kk, m_n, lv, z, c in [
        (10.0, 12.0, 0.0, [1, 0, 0], 0),
        (10.0, 8.0, math.log(4.0), [0, 0, 0], 0),
        (150.0, 100.0, math.log(400.0), [0, 0, 2], 2),
        (150.0, 140.0, math.log(25.0), [0, 1, 0], 2),
    ]:
        s2 = math.log(1 + math.exp(lv) / m_n**2)  # the lognormal with mean m_n, variance exp(lv)
        m = math.log(m_n) - s2 / 2
        terms.append((math.log(kk) - m) ** 2 / (2 * s2) + 0.5 * math.log(s2) + _ce(z, c))
    got = nll_ce(k, shape, mu, log_var, logits, space="log").item()
    assert got == pytest.approx(sum(terms) / 4, rel=1e-4)  # float32
    with pytest.raises(ValueError, match="unknown stiffness space 'cubic'"):
        nll_ce(k, shape, mu, log_var, logits, space="cubic")
