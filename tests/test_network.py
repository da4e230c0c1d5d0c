import warnings

import pytest
import torch
from torch.nn import functional as F

from ohpl.proxy import fused_filter, numba_filter
from ohpl.proxy.network import QNetwork, filter_provenance, parameter_counts
from ohpl.proxy.strided_grad import StridedConv2d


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


def test_states_are_zero_centred():
    x = QNetwork.prepare(torch.tensor([0, 128, 255], dtype=torch.uint8).reshape(1, 1, 1, 3).expand(1, 84, 84, 3))
    assert x[0, :, 0, 0].tolist() == pytest.approx([-0.5, 128 / 255 - 0.5, 0.5], abs=1e-6)


def test_attention_map_has_the_state_size_and_lies_in_0_1():
    net = QNetwork("full")
    x = QNetwork.prepare(torch.randint(0, 256, (2, 84, 84, 3), dtype=torch.uint8))
    with torch.no_grad():
        att = net.filter.attention(x)
    assert att.shape == x.shape and float(att.min()) >= 0 and float(att.max()) <= 1


@pytest.mark.parametrize("impl", ["fused", "numba", "channels_last"])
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


def _filter_grads(net, x):
    x = x.clone().requires_grad_(True)
    y = net.filter(x)
    weights = torch.linspace(-1, 1, y.numel()).reshape(y.shape)  # a loss with every pixel in play
    (y * weights).sum().backward()
    return y.detach(), x.grad, [p.grad.clone() for p in net.filter.parameters()]


@pytest.mark.parametrize("impl", ["fused", "numba"])
@pytest.mark.parametrize("shape", [(3, 3, 37, 53), (2, 3, 84, 84)])
def test_compiled_filter_input_gradient_and_odd_sizes_match_reference(shape, impl):
    """Sizes that are not multiples of the kernel's 4-row and 16-pixel blocks; channels-last input."""
    torch.manual_seed(1)
    ref, fused = QNetwork("full", filter_impl="reference"), QNetwork("full", filter_impl=impl)
    fused.load_state_dict(ref.state_dict())
    x = torch.rand(shape[0], shape[2], shape[3], 3).permute(0, 3, 1, 2)  # strides as from prepare()
    y_ref, gx_ref, gp_ref = _filter_grads(ref, x)
    y, gx, gp = _filter_grads(fused, x)
    assert torch.allclose(y, y_ref, atol=1e-6)
    assert torch.allclose(gx, gx_ref, atol=1e-5)
    for a, b in zip(gp, gp_ref):
        assert torch.allclose(a, b, atol=1e-4, rtol=1e-4)


def test_numba_filter_gives_the_same_bits_each_run():
    torch.manual_seed(2)
    net = QNetwork("full", filter_impl="numba")
    states = torch.randint(0, 256, (4, 84, 84, 3), dtype=torch.uint8)
    runs = []
    for _ in range(2):
        net.zero_grad()
        net(states).sum().backward()
        runs.append([p.grad.clone() for p in net.parameters()])
    assert all(torch.equal(a, b) for a, b in zip(*runs))


def test_fused_filter_gives_the_same_bits_for_any_thread_count():
    torch.manual_seed(2)
    net = QNetwork("full", filter_impl="fused")
    x = torch.rand(5, 3, 84, 84)
    threads = torch.get_num_threads()
    try:
        runs = []
        for n in (1, 2, 3):
            torch.set_num_threads(n)
            for p in net.parameters():
                p.grad = None
            runs.append(_filter_grads(net, x))
    finally:
        torch.set_num_threads(threads)
    for y, gx, gp in runs[1:]:
        assert torch.equal(y, runs[0][0]) and torch.equal(gx, runs[0][1])
        assert all(torch.equal(a, b) for a, b in zip(gp, runs[0][2]))


def test_strided_conv_gradients_match_conv2d():
    torch.manual_seed(3)
    conv = StridedConv2d(3, 16, 8, stride=4)
    for shape in [(4, 3, 84, 84), (2, 3, 86, 87)]:  # the second leaves rows and columns uncovered
        x = torch.rand(*shape, requires_grad=True)
        y = conv(x)
        g = torch.randn_like(y)
        ours = torch.autograd.grad(y, (x, conv.weight, conv.bias), g)
        plain = torch.autograd.grad(F.conv2d(x, conv.weight, conv.bias, stride=4), (x, conv.weight, conv.bias), g)
        for a, b in zip(ours, plain):
            assert torch.allclose(a, b, atol=1e-5)


@pytest.mark.parametrize("with_numba", [True, False])
def test_without_a_compiler_the_fallback_runs_with_one_warning_and_the_reference_gradients(monkeypatch, tmp_path,
                                                                                         with_numba):
    """No compiler: the default networks (an agent builds two) take the Numba fallback, or without
    Numba PyTorch's convs, say which and why in one warning line, record it, and give the
    reference's forward and gradients (relative error at most 1e-5)."""
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("OHPL_CACHE_DIR", str(tmp_path / "cache"))
    if not with_numba:
        monkeypatch.setattr(numba_filter, "_numba", lambda: "Numba is not importable (hidden)")
    expected = "numba" if with_numba else "channels_last"
    fused_filter._library.cache_clear()
    try:
        ok, reason = fused_filter.available()
        assert not ok and "no-such-compiler" in reason
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            nets = [QNetwork("full") for _ in range(2)]
        assert len(caught) == 1 and issubclass(caught[0].category, UserWarning)
        message = str(caught[0].message)
        assert "\n" not in message and "no-such-compiler" in message and repr(expected) in message
        assert ("compiled by Numba" if with_numba else "PyTorch's convs") in message
        assert with_numba or "(hidden)" in message
        assert all(net.filter.impl == expected for net in nets) and filter_provenance()["impl"] == expected
        torch.manual_seed(7)
        ref = QNetwork("full", filter_impl="reference")
        nets[0].load_state_dict(ref.state_dict())
        x = torch.rand(3, 84, 84, 3).permute(0, 3, 1, 2)
        y_ref, gx_ref, gp_ref = _filter_grads(ref, x)
        y, gx, gp = _filter_grads(nets[0], x)
        for a, b in zip([y, gx, *gp], [y_ref, gx_ref, *gp_ref]):
            assert (a - b).norm() <= 1e-5 * b.norm()
    finally:
        fused_filter._library.cache_clear()


def test_fused_filter_rejects_what_it_cannot_compute():
    with pytest.raises(ValueError, match="float32 \\(N, 3, H, W\\) CPU tensors"):
        fused_filter.dynamic_filter(torch.zeros(1, 4, 8, 8), torch.zeros(348))
    with pytest.raises(ValueError, match="takes 348 parameters, got 10"):
        fused_filter.dynamic_filter(torch.zeros(1, 3, 8, 8), torch.zeros(10))


def _run_with(lib, monkeypatch, net, x):
    monkeypatch.setattr(fused_filter, "_library", lambda: lib)
    for p in net.parameters():
        p.grad = None
    return _filter_grads(net, x)


# Every build the tests compile: (march, extra flags). "" is the portable baseline; VW=16 is the
# AVX-512 code shape (16-float vectors, 4-row tiles) lowered to whatever this CPU has.
def _builds():
    """(march, extra flags) of the builds this CPU runs, in the groups claimed to agree bit for
    bit: without FMA (the portable baseline, at each vector width), and with it (the levels this
    CPU has, all with FMA, and the other vector widths at the lowest level). A build for this CPU
    (``native``) is tuned to it, which may split chains of FMAs (GCC does for AMD's Zen): it is
    checked against the reference only."""
    levels = [m for m in fused_filter.marches() if m]
    plain = [("", ()), ("", ("-DVW=16",)), ("", ("-DVW=8",))]
    if not levels:
        return [plain]
    return [plain, [*((m, ()) for m in levels), *((levels[-1], (f"-DVW={vw}",)) for vw in (16, 4))]]


@pytest.mark.slow
def test_every_build_gives_the_same_bits(tmp_path, monkeypatch):
    """Within each group of ``_builds`` (without FMA: the portable build at every vector width; with
    FMA: the levels this CPU has, a build for this CPU, the other vector widths) every build
    computes the same forward and backward bits; each says which vector width and tile it has."""
    folder = tmp_path / "kernels"
    folder.mkdir()
    for builds in _builds():
        libs = [fused_filter.load(fused_filter.build(folder, march, extra)) for march, extra in builds]
        widths = {lib.ohpl_filter_target().decode().split("vectors of ")[1].split()[0] for lib in libs}
        assert {"4", "8", "16"} <= widths, builds
        _assert_same_bits(builds, libs, monkeypatch)
    assert "-march=native" in fused_filter.build_flags("native")
    assert not any(f.startswith("-march") for f in fused_filter.build_flags(""))
    monkeypatch.delenv(fused_filter.MARCH_VAR, raising=False)
    assert fused_filter.marches()[-1] == "" and "native" not in fused_filter.marches()


def _assert_same_bits(builds, libs, monkeypatch):
    torch.manual_seed(4)
    net = QNetwork("full", filter_impl="fused")
    for shape in [(3, 3, 37, 53), (2, 3, 84, 84)]:
        x = torch.rand(*shape)
        (y, gx, gp), *others = (_run_with(lib, monkeypatch, net, x) for lib in libs)
        for build, (y2, gx2, gp2) in zip(builds[1:], others):
            assert torch.equal(y, y2) and torch.equal(gx, gx2), build
            assert all(torch.equal(a, b) for a, b in zip(gp, gp2)), build


@pytest.mark.slow
def test_every_build_matches_the_reference_gradients(tmp_path, monkeypatch):
    """Relative error of the fused forward and gradients against PyTorch's convs at most 1e-5, at
    every build level this CPU runs, the forced portable baseline included."""
    folder = tmp_path / "kernels"
    folder.mkdir()
    torch.manual_seed(5)
    ref = QNetwork("full", filter_impl="reference")
    fused = QNetwork("full", filter_impl="fused")
    fused.load_state_dict(ref.state_dict())
    x = torch.rand(4, 84, 84, 3).permute(0, 3, 1, 2)
    y_ref, gx_ref, gp_ref = _filter_grads(ref, x)
    for march, extra in [*(build for group in _builds() for build in group), ("native", ())]:
        lib = fused_filter.load(fused_filter.build(folder, march, extra))
        y, gx, gp = _run_with(lib, monkeypatch, fused, x)
        for a, b in zip([y, gx, *gp], [y_ref, gx_ref, *gp_ref]):
            assert (a - b).norm() <= 1e-5 * b.norm(), (march, extra)


def test_the_legacy_build_compiles_its_own_source():
    assert fused_filter.source("legacy") == fused_filter.LEGACY_SOURCE != fused_filter.SOURCE
    assert fused_filter.source("") == fused_filter.source("x86-64-v3") == fused_filter.SOURCE
    assert "-ffp-contract=off" not in fused_filter.build_flags("legacy")


def test_kernel_dilations_come_from_the_network(tmp_path, monkeypatch):
    import subprocess

    from ohpl.proxy.network import FILTER_DILATIONS

    assert f"-DOHPL_DILATIONS={','.join(map(str, FILTER_DILATIONS))}" in fused_filter.build_flags("")
    monkeypatch.setattr(fused_filter, "FILTER_DILATIONS", (1, 2, 4))  # the kernel is compiled with what it is given
    with pytest.raises(subprocess.CalledProcessError) as err:
        fused_filter.build(tmp_path, "")
    assert "one dilation per layer" in err.value.stderr


def test_openmp_is_the_runtime_bundled_with_torch(tmp_path, monkeypatch):
    runtime = fused_filter.openmp_runtime()
    if runtime is not None:
        assert runtime.name.startswith(("libgomp", "libiomp")) and "torch" in str(runtime.parent)
    fake = tmp_path / "site-packages" / "torch"  # found in torch's files, whatever this process has loaded
    (fake / "lib").mkdir(parents=True)
    monkeypatch.setattr(fused_filter.torch, "__file__", str(fake / "__init__.py"))
    assert fused_filter.openmp_runtime() is None
    (fake / "lib" / "libgomp-a1b2.so.1").touch()
    assert fused_filter.openmp_runtime() == fake / "lib" / "libgomp-a1b2.so.1"


def test_provenance_records_the_kernel_variant_and_cpu():
    kernel = filter_provenance()["kernel"]
    assert kernel["cpu"] and "vectors of" in kernel["target"] and "tiles of" in kernel["target"]


def test_filter_and_conv1_as_one_give_the_bits_of_the_two_in_turn():
    """QNetwork runs the fused filter and conv1 as one function (conv1's input gradient reaches
    the filter as blocks): every gradient equals that of the filter, then StridedConv2d."""
    torch.manual_seed(6)
    net = QNetwork("full", filter_impl="fused")
    states = torch.randint(0, 256, (5, 84, 84, 3), dtype=torch.uint8)

    def grads(forward):
        net.zero_grad(set_to_none=True)
        (forward() * torch.linspace(-1, 1, 7)).sum().backward()
        return [p.grad.clone() for p in net.parameters()]

    together = grads(lambda: net(states))
    in_turn = grads(lambda: net.head(net.features(net.filter(net.prepare(states)))))
    assert all(torch.equal(a, b) for a, b in zip(together, in_turn))
    with torch.no_grad():
        assert torch.equal(net(states), net.head(net.features(net.filter(net.prepare(states)))))
