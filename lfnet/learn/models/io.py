"""Loading a trained residual network from an ``lfnet-train`` checkpoint."""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn

from lfnet.learn.models.prepare import use_channels_last

__all__ = ["LEGACY_TARGETS", "NET_PREFIX", "load_network"]

#: the LightningModule keeps the network as ``self.net``: its weights are ``state_dict["net.…"]``
NET_PREFIX = "net."

#: where the networks lived when older checkpoints were written → where they live now (``_target_`` prefixes)
LEGACY_TARGETS = {"lfnet.models.": "lfnet.learn.models."}


def load_network(
    path: str | os.PathLike, map_location: str | torch.device = "cpu", channels_last: bool | None = None
) -> nn.Module:
    """Rebuild a trained network from a Lightning checkpoint written by ``lfnet-train``, in eval mode.

    The network's Hydra config (``_target_`` and arguments) is read from the checkpoint's hyper-parameters
    (key ``net``, saved by :class:`lfnet.learn.module.LightFieldModule`), instantiated, and given the ``net.*``
    weights of the checkpoint's ``state_dict``. Only plain data is unpickled (``weights_only=True``). A
    ``_target_`` of an older layout (``lfnet.models.AngularEDSR``, :data:`LEGACY_TARGETS`) names today's class.

    Args:
        path: a ``.ckpt`` file (e.g. ``…/checkpoints/best_unseen_volume.ckpt`` or ``last.ckpt``).
        map_location: device for the weights.
        channels_last: run the convolutions in channels-last format (:func:`use_channels_last`); ``None``: on
            the CPU only, where it is several times faster.

    Returns:
        The network (``eval()`` mode, gradients enabled as usual; wrap calls in ``torch.no_grad()``).

    Raises:
        FileNotFoundError: when ``path`` does not exist.
        ValueError: when the file is not an ``lfnet-train`` checkpoint or its weights do not fit the network.
    """
    path = Path(path).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # pickle errors, truncated files, foreign formats
        raise ValueError(f"{path} cannot be read as a checkpoint: {type(exc).__name__}: {exc}") from exc
    hparams = ckpt.get("hyper_parameters", {}) if isinstance(ckpt, dict) else {}
    net_cfg = hparams.get("net")
    if not isinstance(net_cfg, dict) or "_target_" not in net_cfg:
        raise ValueError(
            f"{path} is not an lfnet-train checkpoint: its hyper-parameters lack the network config 'net' "
            "with a _target_"
        )
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    net_cfg = {**net_cfg, "_target_": _current_target(str(net_cfg["_target_"]))}
    try:
        net = instantiate(net_cfg)
    except InstantiationException as exc:
        raise ValueError(f"{path}: cannot rebuild the network {net_cfg['_target_']!r}: {exc}") from exc
    state = {k[len(NET_PREFIX) :]: v for k, v in ckpt["state_dict"].items() if k.startswith(NET_PREFIX)}
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise ValueError(f"{path}: the weights do not fit {net_cfg['_target_']}: {exc}") from exc
    net = net.to(map_location).eval()
    if channels_last or (channels_last is None and torch.device(map_location).type == "cpu"):
        use_channels_last(net)
    return net


def _current_target(target: str) -> str:
    """``target`` with an old module prefix (:data:`LEGACY_TARGETS`) replaced by today's.

    >>> _current_target("lfnet.models.AngularEDSR"), _current_target("lfnet.learn.models.C3D")
    ('lfnet.learn.models.AngularEDSR', 'lfnet.learn.models.C3D')
    """
    for old, new in LEGACY_TARGETS.items():
        if target.startswith(old):
            return new + target[len(old) :]
    return target
