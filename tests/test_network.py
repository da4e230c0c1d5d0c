import pytest
import torch

from ohpl.network import FILTER_IMPLS, QNetwork, parameter_counts


def test_shapes_and_parameter_counts():
    base, full = QNetwork("base"), QNetwork("full")
    states = torch.randint(0, 256, (5, 84, 84, 3), dtype=torch.uint8)
    assert base(states).shape == (5, 7) and full(states).shape == (5, 7)
    # conv 16@8x8/4 (3,088) + conv 32@4x4/2 (8,224) + fc 2592->256 (663,808) + 256->7 (1,799)
    assert parameter_counts(base) == {"total": 676_919, "filter": 0, "filter_share": 0.0}
    counts = parameter_counts(full)
    assert counts["filter"] == 4 * (27 * 3 + 3) + (3 * 3 + 3) == 348
    assert counts["total"] == 676_919 + 348
    assert counts["filter_share"] == pytest.approx(348 / 677_267)


def test_attention_map_has_the_state_size_and_lies_in_0_1():
    net = QNetwork("full")
    x = QNetwork.prepare(torch.randint(0, 256, (2, 84, 84, 3), dtype=torch.uint8))
    with torch.no_grad():
        att = net.filter.attention(x)
    assert att.shape == x.shape and float(att.min()) >= 0 and float(att.max()) <= 1


@pytest.mark.parametrize("impl", FILTER_IMPLS[1:])
@pytest.mark.parametrize("batch", [1, 32])
def test_fast_filter_equals_reference(impl, batch):
    torch.manual_seed(0)
    ref = QNetwork("full", filter_impl="reference")
    fast = QNetwork("full", filter_impl=impl)
    fast.load_state_dict(ref.state_dict())
    states = torch.randint(0, 256, (batch, 84, 84, 3), dtype=torch.uint8)
    q_ref, q_fast = ref(states), fast(states)
    assert torch.allclose(q_fast, q_ref, atol=1e-5)
    q_ref.sum().backward()
    q_fast.sum().backward()
    for (name, a), b in zip(ref.named_parameters(), fast.parameters()):
        assert torch.allclose(a.grad, b.grad, atol=1e-5, rtol=1e-4), name


def test_unknown_arch_and_bad_states():
    with pytest.raises(ValueError, match="arch must be one of base, full"):
        QNetwork("huge")
    with pytest.raises(ValueError, match="states must be"):
        QNetwork("base")(torch.zeros(1, 3, 84, 84, dtype=torch.uint8))
