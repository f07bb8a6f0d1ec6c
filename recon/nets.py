"""The networks: the 2D-3D net (``CoordNet``) and the multi-view completion nets.

All three are pix2pix ``unet_256``-style U-Nets:

* ``n_down`` stride-2 4x4 convolutions; level ``i`` has
  ``min(base * 2**i, max_channels)`` channels (64-128-256-512-512-512-512-512 at
  the paper size). BatchNorm after every down convolution except the first and
  the innermost; LeakyReLU(0.2) before every down convolution except the first.
* the decoder mirrors it with stride-2 4x4 transposed convolutions, each
  preceded by ReLU and followed by BatchNorm (except the outermost), with the
  encoder feature of the same level concatenated (skip connection).
  Dropout(0.5) follows the ``dropout_inner`` up blocks just outside the
  innermost one (pix2pix: the three 512-channel middle blocks).
* a final activation (``tanh`` by default).

``MultiViewUNet`` runs the same U-Net on every view of a set: the input
``(B, V, C, H, W)`` is folded to ``(B*V, C, H, W)`` (the channel axis stays the
channel axis; see :func:`fold_views`), and at the bottleneck the element-wise
max over the ``V`` views of each set is concatenated to every view's own
bottleneck feature (doubling its channels) before decoding.

Shapes: images are ``(B, C, H, W)`` float32; ``H`` and ``W`` must be divisible by
``2**n_down``. Encodings of inputs and targets are those of ``recon.data.encoding``.
"""

from __future__ import annotations

import logging

import torch
from torch import nn

log = logging.getLogger(__name__)

#: object coordinates are predicted as ``COORD_SCALE * tanh(.)`` (raw xyz, about [-0.5, 0.5])
COORD_SCALE = 0.6

#: net sizes by preset name; ``build_net(kind, **NET_SIZES[name])``
NET_SIZES: dict[str, dict] = {
    # pix2pix unet_256 at 256 x 256: 1 x 1 bottleneck of 512 channels
    "paper": {"n_down": 8, "base": 64, "max_channels": 512, "dropout_inner": 3},
    # for 64 x 64 data: 1 x 1 bottleneck of 128 channels, about 1.7 M parameters (coord)
    "cpu-small": {"n_down": 6, "base": 16, "max_channels": 128, "dropout_inner": 1},
}

_ACTIVATIONS = ("tanh", "sigmoid", "none")


def level_channels(n_down: int, base: int, max_channels: int) -> list[int]:
    """Channels of the ``n_down`` encoder levels: ``min(base * 2**i, max_channels)``."""
    return [min(base * 2**i, max_channels) for i in range(n_down)]


def check_size(h: int, w: int, n_down: int, what: str = "input") -> None:
    """Raise ``ValueError`` unless ``h`` and ``w`` are divisible by ``2**n_down``."""
    f = 2**n_down
    if h % f or w % f or h < f or w < f:
        raise ValueError(
            f"{what}: spatial size {h}x{w} is not a positive multiple of 2**n_down = {f} "
            f"(n_down={n_down}); use a size divisible by {f} or fewer down layers")


def fold_views(x: torch.Tensor) -> torch.Tensor:
    """``(B, V, C, H, W)`` -> ``(B*V, C, H, W)``: row ``b*V + v`` is ``x[b, v]``.

    Only the two leading axes are merged, so channel ``c`` of view ``v`` stays
    channel ``c`` of row ``b*V + v``. (Reshaping views stacked as
    ``(B, V*H, W, C)`` straight to ``(B*V, C, H, W)`` without moving the channel
    axis first scrambles channels and pixels.)
    """
    if x.dim() != 5:
        raise ValueError(f"fold_views: expected (B, V, C, H, W), got shape {tuple(x.shape)}")
    b, v = x.shape[:2]
    return x.reshape(b * v, *x.shape[2:])


def unfold_views(x: torch.Tensor, views: int) -> torch.Tensor:
    """``(B*V, C, H, W)`` -> ``(B, V, C, H, W)``, the inverse of :func:`fold_views`."""
    if x.dim() != 4 or x.shape[0] % views:
        raise ValueError(f"unfold_views: expected (B*{views}, C, H, W), got shape {tuple(x.shape)}")
    return x.reshape(x.shape[0] // views, views, *x.shape[1:])


class UNet(nn.Module):
    """pix2pix ``unet_256``-style U-Net: ``(B, in_channels, H, W)`` -> ``(B, out_channels, H, W)``.

    Args:
        in_channels, out_channels: image channels in and out.
        n_down: number of stride-2 down convolutions; ``H`` and ``W`` must be
            divisible by ``2**n_down``.
        base: channels of the first level (``ngf``); level ``i`` has
            ``min(base * 2**i, max_channels)``.
        max_channels: channel cap (512 in pix2pix).
        dropout_inner: number of up blocks, counted outward from the one next
            to the innermost, followed by Dropout(0.5) (3 in pix2pix).
        out_activation: ``"tanh"``, ``"sigmoid"`` or ``"none"``.
        bottleneck_factor: the innermost up block takes ``bottleneck_factor``
            times the bottleneck channels (2 when another feature of the same
            size is concatenated to the bottleneck, as in ``MultiViewUNet``).
    """

    def __init__(self, in_channels: int, out_channels: int, n_down: int = 8, base: int = 64,
                 max_channels: int = 512, dropout_inner: int = 3, out_activation: str = "tanh",
                 bottleneck_factor: int = 1):
        super().__init__()
        for name, val in (("in_channels", in_channels), ("out_channels", out_channels),
                          ("n_down", n_down), ("base", base), ("max_channels", max_channels),
                          ("bottleneck_factor", bottleneck_factor)):
            if not isinstance(val, int) or val < 1:
                raise ValueError(f"UNet: {name} must be a positive int, got {val!r}")
        if not isinstance(dropout_inner, int) or dropout_inner < 0:
            raise ValueError(f"UNet: dropout_inner must be an int >= 0, got {dropout_inner!r}")
        if out_activation not in _ACTIVATIONS:
            raise ValueError(f"UNet: out_activation must be one of {_ACTIVATIONS}, got {out_activation!r}")
        self.in_channels, self.out_channels, self.n_down = in_channels, out_channels, n_down
        ch = level_channels(n_down, base, max_channels)
        self.channels = ch
        n = n_down

        downs = []
        for i in range(n):
            cin = in_channels if i == 0 else ch[i - 1]
            norm = 0 < i < n - 1
            layers: list[nn.Module] = []
            if i > 0:
                layers.append(nn.LeakyReLU(0.2))
            layers.append(nn.Conv2d(cin, ch[i], 4, stride=2, padding=1, bias=not norm))
            if norm:
                layers.append(nn.BatchNorm2d(ch[i]))
            downs.append(nn.Sequential(*layers))
        self.downs = nn.ModuleList(downs)

        # ups[j] is the up block of level i = n-1-j (ups[0] is the innermost)
        ups = []
        for i in range(n - 1, -1, -1):
            cin = ch[i] * (bottleneck_factor if i == n - 1 else 2)
            cout = out_channels if i == 0 else ch[i - 1]
            layers = [nn.ReLU(), nn.ConvTranspose2d(cin, cout, 4, stride=2, padding=1, bias=i == 0)]
            if i > 0:
                layers.append(nn.BatchNorm2d(cout))
                if n - 1 - dropout_inner <= i < n - 1:
                    layers.append(nn.Dropout(0.5))
            elif out_activation == "tanh":
                layers.append(nn.Tanh())
            elif out_activation == "sigmoid":
                layers.append(nn.Sigmoid())
            ups.append(nn.Sequential(*layers))
        self.ups = nn.ModuleList(ups)

    def encode(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Encoder features, outermost first; the last one is the bottleneck
        ``(B, channels[-1], H / 2**n_down, W / 2**n_down)``."""
        if x.dim() != 4 or x.shape[1] != self.in_channels:
            raise ValueError(f"UNet: expected input (B, {self.in_channels}, H, W), got shape {tuple(x.shape)}")
        check_size(x.shape[-2], x.shape[-1], self.n_down)
        feats = []
        for down in self.downs:
            x = down(x)
            feats.append(x)
        return feats

    def decode(self, feats: list[torch.Tensor]) -> torch.Tensor:
        """Decoder over :meth:`encode`'s features (the bottleneck may have been widened)."""
        x = feats[-1]
        n = self.n_down
        for j, up in enumerate(self.ups):
            x = up(x)
            i = n - 1 - j
            if i > 0:
                x = torch.cat([feats[i - 1], x], dim=1)
        return x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(x))


class CoordNet(nn.Module):
    """The 2D-3D net: encoded RGB ``(B, 3, H, W)`` in [-1, 1] -> object
    coordinates ``(B, 3, H, W)`` float32, raw object-frame xyz as
    ``COORD_SCALE * tanh(.)`` (within +-0.6)."""

    def __init__(self, n_down: int = 8, base: int = 64, max_channels: int = 512, dropout_inner: int = 3):
        super().__init__()
        self.unet = UNet(3, 3, n_down=n_down, base=base, max_channels=max_channels,
                         dropout_inner=dropout_inner, out_activation="tanh")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return COORD_SCALE * self.unet(x)


class MultiViewUNet(nn.Module):
    """U-Net over view sets with a cross-view max pool at the bottleneck.

    ``(B, V, in_channels, H, W)`` -> ``(B, V, out_channels, H, W)``. The same
    weights run on all ``B*V`` views; at the bottleneck each view's feature is
    concatenated with the element-wise max over the ``V`` views of its set.

    Args:
        views: the number of views per set ``V`` (8 fixed views).
        cross_view: ``"max"`` (the method) or ``"none"`` (zeros in place of the
            pooled feature, so views are processed independently; for ablations
            and tests; same weights shape).
        the rest as in :class:`UNet`.
    """

    def __init__(self, in_channels: int, out_channels: int, views: int = 8, n_down: int = 8,
                 base: int = 64, max_channels: int = 512, dropout_inner: int = 3,
                 out_activation: str = "tanh", cross_view: str = "max"):
        super().__init__()
        if not isinstance(views, int) or views < 1:
            raise ValueError(f"MultiViewUNet: views must be a positive int, got {views!r}")
        if cross_view not in ("max", "none"):
            raise ValueError(f"MultiViewUNet: cross_view must be 'max' or 'none', got {cross_view!r}")
        self.views, self.cross_view = views, cross_view
        self.in_channels, self.out_channels = in_channels, out_channels
        self.unet = UNet(in_channels, out_channels, n_down=n_down, base=base, max_channels=max_channels,
                         dropout_inner=dropout_inner, out_activation=out_activation, bottleneck_factor=2)

    def pool(self, bottleneck: torch.Tensor) -> torch.Tensor:
        """``(B*V, C, h, w)`` -> ``(B*V, 2C, h, w)``: each view's feature, then the
        max over its set's views (zeros when ``cross_view == "none"``)."""
        v = self.views
        if self.cross_view == "none":
            pooled = torch.zeros_like(bottleneck)
        else:
            sets = unfold_views(bottleneck, v)                      # (B, V, C, h, w)
            pooled = fold_views(sets.amax(dim=1, keepdim=True).expand_as(sets))
        return torch.cat([bottleneck, pooled], dim=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 5 or x.shape[1] != self.views or x.shape[2] != self.in_channels:
            raise ValueError(f"MultiViewUNet: expected input (B, {self.views}, {self.in_channels}, H, W) "
                             f"({self.views} views of {self.in_channels} channels), got shape {tuple(x.shape)}")
        feats = self.unet.encode(fold_views(x))
        feats[-1] = self.pool(feats[-1])
        return unfold_views(self.unet.decode(feats), self.views)


#: what each kind of net reads and writes: (in channels, out channels) per image or view
NET_KINDS = {
    "coord": (3, 3),   # encoded RGB -> raw object xyz
    "mdcn": (1, 1),    # encoded depth per fixed view
    "mtdcn": (4, 4),   # (r, g, b, depth) encoded per fixed view
}


def build_net(kind: str, n_down: int = 8, base: int = 64, max_channels: int = 512,
              dropout_inner: int = 3, views: int = 8, mask_head: bool = False) -> nn.Module:
    """The net of ``kind`` (``"coord"``, ``"mdcn"`` or ``"mtdcn"``) at the given size.

    ``coord``: :class:`CoordNet` ``(B, 3, H, W) -> (B, 3, H, W)``.
    ``mdcn``: :class:`MultiViewUNet` ``(B, V, 1, H, W) -> (B, V, 1, H, W)``, tanh.
    ``mtdcn``: :class:`MultiViewUNet` ``(B, V, 4, H, W) -> (B, V, 4, H, W)``,
    channels (r, g, b, depth) in and out, tanh.
    ``views`` applies to the multi-view nets only.
    ``mask_head`` (multi-view nets only): one more output channel, last, that says
    whether each pixel is object (> 0) or empty (< 0), so that the value channels
    are trained on object pixels only and never blend object and background at
    silhouettes (see :func:`recon.train.losses.loss_fn` and :func:`recon.data.encoding.decode_with_mask`).
    """
    size = dict(n_down=n_down, base=base, max_channels=max_channels, dropout_inner=dropout_inner)
    if mask_head and kind not in ("mdcn", "mtdcn"):
        raise ValueError("build_net: mask_head applies to the completion nets (mdcn, mtdcn) only")
    if kind == "coord":
        return CoordNet(**size)
    if kind in ("mdcn", "mtdcn"):
        c = NET_KINDS[kind][0]
        net = MultiViewUNet(c, c + int(bool(mask_head)), views=views, out_activation="tanh", **size)
        net.mask_head = bool(mask_head)
        return net
    raise ValueError(f"build_net: kind must be one of {sorted(NET_KINDS)}, got {kind!r}")


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
