"""Shapes, sizes, view pooling and channel layout of recon.nets; each net can overfit one sample."""

import pytest
import torch

from recon.nets import (COORD_SCALE, NET_SIZES, MultiViewUNet, UNet, build_net, fold_views,
                        level_channels, unfold_views)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.mark.parametrize("n_down,base,h,w", [(1, 4, 8, 8), (3, 8, 32, 32), (5, 8, 64, 64),
                                             (4, 16, 48, 48), (3, 4, 16, 40)])
def test_unet_shapes(n_down, base, h, w):
    net = UNet(2, 5, n_down=n_down, base=base, max_channels=32, dropout_inner=1).eval()
    y = net(torch.randn(2, 2, h, w))
    assert y.shape == (2, 5, h, w)
    assert y.abs().max() <= 1.0  # tanh
    feats = net.encode(torch.randn(1, 2, h, w))
    assert [f.shape[1] for f in feats] == level_channels(n_down, base, 32)
    assert feats[-1].shape[-2:] == (h // 2**n_down, w // 2**n_down)


@pytest.mark.parametrize("kind,c", [("coord", 3), ("mdcn", 1), ("mtdcn", 4)])
def test_build_net_shapes(kind, c):
    net = build_net(kind, n_down=4, base=8, max_channels=32, dropout_inner=1).eval()
    if kind == "coord":
        x = torch.randn(3, c, 32, 32)
        y = net(x)
        assert y.shape == (3, 3, 32, 32)
        assert y.abs().max() <= COORD_SCALE
    else:
        x = torch.randn(2, 8, c, 32, 32)
        assert net(x).shape == (2, 8, c, 32, 32)


def test_paper_size_layout():
    net = build_net("coord", **NET_SIZES["paper"])
    downs = [m for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [d.out_channels for d in downs] == [64, 128, 256, 512, 512, 512, 512, 512]
    bns = [m for m in net.unet.downs.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert len(bns) == 6  # not on the first, not on the innermost
    drops = [j for j, up in enumerate(net.unet.ups) if any(isinstance(m, torch.nn.Dropout) for m in up)]
    assert drops == [1, 2, 3]  # the three 512-channel blocks next to the innermost
    net.eval()
    with torch.no_grad():
        assert net(torch.zeros(1, 3, 256, 256)).shape == (1, 3, 256, 256)
    mv = build_net("mtdcn", **NET_SIZES["paper"])
    assert mv.unet.ups[0][1].in_channels == 1024  # bottleneck 512 + pooled 512


@pytest.mark.parametrize("h,w", [(48, 48), (64, 40), (16, 16)])
def test_size_not_divisible(h, w):
    net = UNet(3, 3, n_down=5, base=4)
    with pytest.raises(ValueError, match=r"2\*\*n_down = 32"):
        net(torch.zeros(1, 3, h, w))
    mv = MultiViewUNet(1, 1, n_down=5, base=4)
    with pytest.raises(ValueError, match="not a positive multiple"):
        mv(torch.zeros(1, 8, 1, h, w))


def test_bad_arguments():
    with pytest.raises(ValueError, match="channels"):
        MultiViewUNet(4, 4, n_down=3, base=4)(torch.zeros(1, 8, 3, 16, 16))
    with pytest.raises(ValueError, match="views"):
        MultiViewUNet(4, 4, n_down=3, base=4)(torch.zeros(1, 7, 4, 16, 16))
    with pytest.raises(ValueError, match="kind"):
        build_net("voxel")
    with pytest.raises(ValueError, match="out_activation"):
        UNet(3, 3, out_activation="relu")


# --- channel layout ------------------------------------------------------------------------------

def _labelled(b=2, v=8, c=4, h=4, w=4):
    """x[b, v, c, i, j] = 1000 b + 100 v + 10 c + (a pixel code < 10): distinct per (b, v, c)."""
    x = torch.zeros(b, v, c, h, w)
    x += 1000 * torch.arange(b).view(b, 1, 1, 1, 1) + 100 * torch.arange(v).view(1, v, 1, 1, 1)
    x += 10 * torch.arange(c).view(1, 1, c, 1, 1)
    x += (torch.arange(h * w).view(1, 1, 1, h, w) % 10) * 0.5
    return x


def test_fold_views_keeps_channels():
    x = _labelled()
    y = fold_views(x)
    assert y.shape == (16, 4, 4, 4)
    for b in range(2):
        for v in range(8):
            for c in range(4):
                assert torch.equal(y[b * 8 + v, c], x[b, v, c])
    assert torch.equal(unfold_views(y, 8), x)


def test_authors_raw_view_scrambles_channels():
    """Views stacked vertically with channels last, (B, V*H, W, C) as in the
    authors' 2048 x 256 x 4 images: a raw .view to (B*V, C, H, W) mixes channels;
    moving the channel axis first gives back what fold_views expects."""
    x = _labelled()
    b, v, c, h, w = x.shape
    stacked = x.permute(0, 1, 3, 4, 2).reshape(b, v * h, w, c)
    raw = stacked.reshape(b * v, c, h, w)            # the authors' reshape
    assert not torch.equal(raw, fold_views(x))
    # channel 1 of view 3 of set 0 should hold only values 10..19 + 300; the raw view does not
    assert not torch.all((raw[3, 1] >= 310) & (raw[3, 1] < 320))
    right = stacked.reshape(b, v, h, w, c).permute(0, 1, 4, 2, 3)
    assert torch.equal(fold_views(right), fold_views(x))


def _reference_forward(net: MultiViewUNet, x: torch.Tensor) -> torch.Tensor:
    """Slow reference: encode each view on its own (slicing x[:, v]), take the
    max of the bottlenecks over views by a loop, decode each view on its own."""
    b, v = x.shape[:2]
    feats = [net.unet.encode(x[:, k]) for k in range(v)]
    pooled = feats[0][-1]
    for k in range(1, v):
        pooled = torch.maximum(pooled, feats[k][-1])
    outs = []
    for k in range(v):
        f = list(feats[k])
        f[-1] = torch.cat([f[-1], pooled], 1)
        outs.append(net.unet.decode(f))
    return torch.stack(outs, 1)


def test_multiview_matches_per_view_reference():
    net = MultiViewUNet(4, 4, views=8, n_down=3, base=8, dropout_inner=1).eval()
    x = torch.randn(2, 8, 4, 16, 16)
    with torch.no_grad():
        y = net(x)
        ref = _reference_forward(net, x)
    torch.testing.assert_close(y, ref, rtol=1e-5, atol=1e-6)


def test_views_interact_only_through_pool():
    torch.manual_seed(1)
    pooled = MultiViewUNet(2, 2, views=8, n_down=3, base=8, dropout_inner=1).eval()
    alone = MultiViewUNet(2, 2, views=8, n_down=3, base=8, dropout_inner=1, cross_view="none").eval()
    alone.load_state_dict(pooled.state_dict())
    x = torch.randn(1, 8, 2, 16, 16)
    x2 = x.clone()
    x2[0, 0] += 3.0 * torch.randn(2, 16, 16)
    with torch.no_grad():
        a, a2 = alone(x), alone(x2)
        p, p2 = pooled(x), pooled(x2)
    # without the pooled branch, the other views do not see view 0
    torch.testing.assert_close(a[:, 1:], a2[:, 1:], rtol=0, atol=1e-6)
    assert (a[:, 0] - a2[:, 0]).abs().max() > 1e-3
    # with it, they do
    assert (p[:, 1:] - p2[:, 1:]).abs().amax(dim=(0, 2, 3, 4)).min() > 1e-5


def test_permutation_equivariance():
    net = MultiViewUNet(4, 4, views=8, n_down=3, base=8, dropout_inner=1).eval()
    x = torch.randn(2, 8, 4, 16, 16)
    perm = torch.tensor([3, 0, 7, 1, 6, 2, 5, 4])
    with torch.no_grad():
        y = net(x)
        yp = net(x[:, perm])
    torch.testing.assert_close(yp, y[:, perm], rtol=1e-5, atol=1e-6)


def test_sets_do_not_mix():
    """Two sets in a batch: changing set 1 does not change set 0 (eval mode)."""
    net = MultiViewUNet(1, 1, views=8, n_down=3, base=8).eval()
    x = torch.randn(2, 8, 1, 16, 16)
    x2 = x.clone()
    x2[1] += 2.0
    with torch.no_grad():
        torch.testing.assert_close(net(x)[0], net(x2)[0], rtol=0, atol=1e-6)


# --- overfitting one sample ------------------------------------------------------------------------

def _smooth(shape, seed, lo=-0.8, hi=0.8):
    """A smooth random field of ``shape`` (..., H, W) in [lo, hi]."""
    g = torch.Generator().manual_seed(seed)
    *lead, h, w = shape
    coarse = torch.rand(*lead, 4, 4, generator=g)
    up = torch.nn.functional.interpolate(coarse.reshape(-1, 1, 4, 4), size=(h, w), mode="bicubic",
                                         align_corners=True).reshape(shape)
    return lo + (hi - lo) * (up - up.min()) / (up.max() - up.min())


def _overfit(net, x, y, steps=400, lr=2e-3):
    opt = torch.optim.Adam(net.parameters(), lr=lr, betas=(0.5, 0.999))
    net.train()
    losses = []
    for _ in range(steps):
        loss = (net(x) - y).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    return losses[0], losses[-1]


@pytest.fixture
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny nets: threads only add contention
    yield
    torch.set_num_threads(n)


@pytest.mark.parametrize("kind", ["coord", "mdcn", "mtdcn"])
def test_overfits_one_sample(kind, one_thread):
    net = build_net(kind, n_down=3, base=16, max_channels=64, dropout_inner=0)
    if kind == "coord":
        x = _smooth((1, 3, 16, 16), 1, -1, 1)
        y = _smooth((1, 3, 16, 16), 2, -0.5, 0.5)
    else:
        c = 1 if kind == "mdcn" else 4
        x = _smooth((1, 8, c, 16, 16), 3, -1, 1)
        y = _smooth((1, 8, c, 16, 16), 4, -0.9, 0.9)
    first, last = _overfit(net, x, y)
    assert last < 0.05, (first, last)
    assert last < 0.1 * first, (first, last)
