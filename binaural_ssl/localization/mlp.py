"""
The classifier of the IC output (Sec. II): an MLP with ``|S^IC| / 2`` hidden units, Eq. (10).

The input is the Eq. (9) channel softmax of ``S^IC`` (``I * K`` values), standardized with the
training mean and standard deviation; one hidden layer of ``I * K // 2`` tanh units; ``K``
outputs whose softmax is the posterior over the trained angles (Eq. 10 takes its maximum as
the decision). Trained with torch (cross-entropy on one-hot or soft targets, Adam); the weights
are plain arrays, so a model file holds no code.

Beyond the paper (its future work, "1-degree resolution by regression"): a regression head,
a small net of the same kind with one output, reads the Eq. (9) input and the Eq. (10)
posterior (``regression_features``) and is trained on the continuous azimuth of frontal
training windows (the simulator renders any angle). It gives a sub-bin azimuth where the
posterior says the talker is frontal; the localizer falls back to interpolating the posterior
elsewhere.
"""

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import ClassVar, Self

from binaural_ssl.errors import ParameterError
import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class NetWeights:
    """
    The arrays of a one-hidden-layer tanh net (``NET_ARRAYS``), shared by its two kinds.

    ``input_mean, input_std`` standardize the input, ``w1, b1`` the hidden layer, ``w2, b2``
    the output layer; ``MLPWeights`` and ``RegressionWeights`` give the shapes. In the model
    file each array is stored as ``PREFIX_name``.
    """

    input_mean: npt.NDArray[np.float32]
    input_std: npt.NDArray[np.float32]
    w1: npt.NDArray[np.float32]
    b1: npt.NDArray[np.float32]
    w2: npt.NDArray[np.float32]
    b2: npt.NDArray[np.float32]

    PREFIX: ClassVar[str] = ''

    def arrays(self) -> dict[str, npt.NDArray[np.float32]]:
        """Return the ``NET_ARRAYS`` by stored name, ``PREFIX_name`` (for the model file)."""
        return {f'{self.PREFIX}_{name}': getattr(self, name) for name in NET_ARRAYS}

    @classmethod
    def from_arrays(cls, arrays: dict, **extra) -> Self:
        """Return the net whose ``NET_ARRAYS`` are stored as ``PREFIX_name`` in ``arrays``."""
        return cls(**{name: arrays[f'{cls.PREFIX}_{name}'].astype(np.float32)
                      for name in NET_ARRAYS}, **extra)


# The arrays of a one-hidden-layer net, as stored in the model file (prefixed by the net).
NET_ARRAYS = tuple(f.name for f in fields(NetWeights))


@dataclass(frozen=True)
class MLPWeights(NetWeights):
    """
    Parameters of the trained MLP, as numpy arrays.

    Attributes
    ----------
    input_mean, input_std : np.ndarray, shape (D,)
        Standardization of the flattened Eq. (9) input (``D = I * K``).
    w1 : np.ndarray, shape (H, D)
        Hidden layer weights, ``H = D // 2``; ``b1`` shape (H,).
    w2 : np.ndarray, shape (K, H)
        Output layer weights; ``b2`` shape (K,).

    """

    PREFIX: ClassVar[str] = 'mlp'


@dataclass(frozen=True)
class RegressionWeights(NetWeights):
    """
    Parameters of the trained regression head (one tanh hidden layer, one linear output).

    Attributes
    ----------
    input_mean, input_std : np.ndarray, shape (D,)
        Standardization of ``regression_features`` (``D = I * K + K``).
    w1, b1, w2, b2 : np.ndarray
        Layers, shapes (H, D), (H,), (1, H), (1,); the output times ``scale_deg`` is the
        azimuth (deg).
    scale_deg : float
        Output scale (deg).
    span_deg : float
        The head was trained on windows with ``|azimuth| <= span_deg``.

    """

    scale_deg: float
    span_deg: float

    PREFIX: ClassVar[str] = 'reg'


def regression_features(inputs: npt.NDArray[np.floating],
                        posterior: npt.NDArray[np.floating]) -> npt.NDArray[np.float32]:
    """
    Return the regression head's input: the flattened Eq. (9) input and the Eq. (10) posterior.

    Parameters
    ----------
    inputs : np.ndarray, shape (N, I, K)
        Channel softmax of ``S^IC``.
    posterior : np.ndarray, shape (N, K)
        The MLP's posterior of the same windows.

    Returns
    -------
    np.ndarray, shape (N, I * K + K)

    """
    inputs = np.asarray(inputs, dtype=np.float32)
    return np.concatenate([inputs.reshape(len(inputs), -1),
                           np.asarray(posterior, dtype=np.float32)], axis=1)


def resolve_device(device: str):
    """Return a torch device for 'cpu' or 'cuda', with a clear error when CUDA is absent."""
    import torch

    if device == 'cpu':
        return torch.device('cpu')
    if device.startswith('cuda'):
        if not torch.cuda.is_available():
            raise ParameterError(f'device {device!r} requested but CUDA is not available '
                                 '(this torch build or machine has no GPU); use --device cpu')
        return torch.device(device)
    raise ParameterError(f"device must be 'cpu' or 'cuda[:N]', got {device!r}")


def _build(d_in: int, n_hidden: int, n_out: int):
    import torch

    return torch.nn.Sequential(torch.nn.Linear(d_in, n_hidden), torch.nn.Tanh(),
                               torch.nn.Linear(n_hidden, n_out))


def train_mlp(inputs: npt.NDArray[np.floating], targets: npt.NDArray[np.floating], *,
              seed: int, epochs: int = 60, batch_size: int = 128, learning_rate: float = 2e-3,
              weight_decay: float = 1e-4, device: str = 'cpu',
              progress: Callable[[str], None] | None = None) -> MLPWeights:
    """
    Train the MLP on Eq. (9) inputs.

    Parameters
    ----------
    inputs : np.ndarray, shape (N, I, K)
        Channel softmax of ``S^IC`` per training window.
    targets : np.ndarray, shape (N, K)
        Target distribution over the angles (one-hot, or split between two neighbours for
        an off-grid source).
    seed : int
        Seed of the torch generator (initialization and batch order).
    epochs, batch_size, learning_rate, weight_decay : optional
        Adam training schedule.
    device : str
        'cpu' (default) or 'cuda'.
    progress : callable, optional
        Called with one line of text per few epochs.

    Returns
    -------
    MLPWeights

    """
    def loss(torch, logits, y):
        return torch.sum(-y * torch.log_softmax(logits, dim=1), dim=1).mean()

    def report(torch, out, y):
        return f'train accuracy {100 * float((out.argmax(1) == y.argmax(1)).float().mean()):.1f} %'

    x = np.asarray(inputs, dtype=np.float32).reshape(len(inputs), -1)
    mean, std, arrays = _fit(x, np.asarray(targets, dtype=np.float32), loss, report,
                             n_hidden=max(1, x.shape[1] // 2), seed=seed, epochs=epochs,
                             batch_size=batch_size, learning_rate=learning_rate,
                             weight_decay=weight_decay, device=device, progress=progress,
                             what='mlp')
    return MLPWeights(mean, std, *arrays)


def train_regressor(features: npt.NDArray[np.floating], azimuths_deg: npt.NDArray[np.floating],
                    *, seed: int, span_deg: float, n_hidden: int = 64, epochs: int = 40,
                    batch_size: int = 128, learning_rate: float = 2e-3,
                    weight_decay: float = 1e-2, n_heads: int = 1, device: str = 'cpu',
                    progress: Callable[[str], None] | None = None) -> RegressionWeights:
    """
    Train the regression head on windows with a known continuous azimuth.

    With ``n_heads > 1`` that many heads are trained from seeds ``seed, seed + 1, ...`` and
    averaged. All share the input standardization, so their mean is itself one net of the
    same kind, with ``n_heads * n_hidden`` hidden units and output weights divided by
    ``n_heads``: the model file and the localizer see one head.

    Parameters
    ----------
    features : np.ndarray, shape (N, D)
        ``regression_features`` per training window (all with ``|azimuth| <= span_deg``).
    azimuths_deg : np.ndarray, shape (N,)
        True head-relative azimuth of each window (deg).
    seed : int
        Seed of initialization and batch order.
    span_deg : float
        Azimuth range the windows were chosen from (stored with the head; sets the scale).
    n_hidden, epochs, batch_size, learning_rate, weight_decay, device, progress : optional
        As ``train_mlp``; the loss is the Huber loss (1 deg) of the azimuth in degrees.
    n_heads : int
        Heads averaged (1..20).

    Returns
    -------
    RegressionWeights

    """
    scale = float(span_deg)

    def loss(torch, out, y):
        return torch.nn.functional.smooth_l1_loss(out * scale, y * scale, beta=1.0)

    def report(torch, out, y):
        return f'train MAE {float((out - y).abs().mean()) * scale:.2f} deg'

    if not 1 <= n_heads <= 20:
        raise ParameterError(f'n_heads must be between 1 and 20, got {n_heads}')
    x = np.asarray(features, dtype=np.float32)
    y = (np.asarray(azimuths_deg, dtype=np.float32) / scale).reshape(-1, 1)
    heads = []
    for k in range(n_heads):
        mean, std, arrays = _fit(
            x, y, loss, report, n_hidden=n_hidden, seed=seed + k, epochs=epochs,
            batch_size=batch_size, learning_rate=learning_rate, weight_decay=weight_decay,
            device=device, progress=progress,
            what='regression head' + (f' {k + 1}/{n_heads}' if n_heads > 1 else ''))
        heads.append(arrays)
    w1, b1, w2, b2 = (np.concatenate([h[i] for h in heads], axis=-1 if i == 2 else 0)
                      for i in range(4))
    return RegressionWeights(mean, std, w1, b1, w2 / n_heads,
                             (b2.reshape(n_heads, -1).mean(axis=0)).astype(np.float32),
                             scale_deg=scale, span_deg=float(span_deg))


def _fit(x, y, loss, report, *, n_hidden, seed, epochs, batch_size, learning_rate,
         weight_decay, device, progress, what):
    """Train a one-hidden-layer tanh net with Adam; return (mean, std, [w1, b1, w2, b2])."""
    import torch

    dev = resolve_device(device)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)   # a tiny net: more threads only contend on a shared machine
    try:
        mean = x.mean(axis=0)
        std = x.std(axis=0) + 1e-6
        gen = torch.Generator().manual_seed(int(seed))
        torch.manual_seed(int(seed))
        net = _build(x.shape[1], n_hidden, y.shape[1]).to(dev)
        xt = torch.from_numpy((x - mean) / std).to(dev)
        yt = torch.from_numpy(y).to(dev)
        opt = torch.optim.Adam(net.parameters(), lr=learning_rate, weight_decay=weight_decay)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs))
        n = xt.shape[0]
        for epoch in range(epochs):
            order = torch.randperm(n, generator=gen).to(dev)
            total = 0.0
            for start in range(0, n, batch_size):
                idx = order[start:start + batch_size]
                value = loss(torch, net(xt[idx]), yt[idx])
                opt.zero_grad()
                value.backward()
                opt.step()
                total += float(value.detach()) * len(idx)
            sched.step()
            if progress is not None and (epoch % 10 == 0 or epoch == epochs - 1):
                with torch.no_grad():
                    text = report(torch, net(xt), yt)
                progress(f'{what} epoch {epoch + 1}/{epochs}: loss {total / n:.4f}, {text}')
    finally:
        torch.set_num_threads(threads)
    layers = [m for m in net if isinstance(m, torch.nn.Linear)]
    arrays = [p.detach().cpu().numpy().astype(np.float32)
              for lin in layers for p in (lin.weight, lin.bias)]
    return mean.astype(np.float32), std.astype(np.float32), arrays


class MLPClassifier:
    """
    Inference with trained ``MLPWeights`` (or ``RegressionWeights``).

    On the CPU the net (one tanh layer of a few thousand weights) is computed with numpy, in
    float32 as torch does: as fast, and a node that localizes does not import torch (about
    2 s of its start-up). Other devices use the torch module.
    """

    def __init__(self, weights: NetWeights, *,
                 device: str = 'cpu') -> None:
        """Keep the arrays; for a device other than the CPU, build the torch module."""
        self.mean = weights.input_mean
        self.std = weights.input_std
        self._arrays = tuple(np.asarray(a, dtype=np.float32)
                             for a in (weights.w1, weights.b1, weights.w2, weights.b2))
        self._torch = None
        if device == 'cpu':
            self.device = device
            return
        import torch

        self._torch = torch
        self.device = resolve_device(device)
        d_in = weights.w1.shape[1]
        self.net = _build(d_in, weights.w1.shape[0], weights.w2.shape[0])
        with torch.no_grad():
            self.net[0].weight.copy_(torch.from_numpy(weights.w1))
            self.net[0].bias.copy_(torch.from_numpy(weights.b1))
            self.net[2].weight.copy_(torch.from_numpy(weights.w2))
            self.net[2].bias.copy_(torch.from_numpy(weights.b2))
        self.net = self.net.to(self.device).eval()

    def posterior(self, inputs: npt.NDArray[np.floating]) -> npt.NDArray[np.float64]:
        """
        Return Eq. (10)'s softmax over the angles.

        Parameters
        ----------
        inputs : np.ndarray, shape (N, I, K)
            Eq. (9) inputs.

        Returns
        -------
        np.ndarray, shape (N, K)

        """
        torch = self._torch
        if torch is None:
            logits = self._forward(inputs)
            exp = np.exp(logits - logits.max(axis=1, keepdims=True))
            return (exp / exp.sum(axis=1, keepdims=True)).astype(np.float64)
        with torch.no_grad():
            out = torch.softmax(self._forward(inputs), dim=1)
        return out.cpu().numpy().astype(np.float64)

    def _forward(self, inputs: npt.NDArray[np.floating]):
        x = (np.asarray(inputs, dtype=np.float32).reshape(len(inputs), -1) - self.mean) / self.std
        if self._torch is None:
            w1, b1, w2, b2 = self._arrays
            hidden = np.tanh(x.astype(np.float32) @ w1.T + b1)
            return hidden @ w2.T + b2
        return self.net(self._torch.from_numpy(x).to(self.device))


class Regressor(MLPClassifier):
    """Inference with trained ``RegressionWeights``: the continuous azimuth of each window."""

    def __init__(self, weights: RegressionWeights, *, device: str = 'cpu') -> None:
        """Build the torch module from the arrays."""
        super().__init__(weights, device=device)
        self.scale_deg = float(weights.scale_deg)
        self.span_deg = float(weights.span_deg)

    def azimuth_deg(self, features: npt.NDArray[np.floating]) -> npt.NDArray[np.float64]:
        """
        Return the regressed azimuth (deg) per window.

        Parameters
        ----------
        features : np.ndarray, shape (N, D)
            ``regression_features`` of the windows.

        Returns
        -------
        np.ndarray, shape (N,)

        """
        if self._torch is None:
            return self._forward(features)[:, 0].astype(np.float64) * self.scale_deg
        with self._torch.no_grad():
            out = self._forward(features)[:, 0]
        return out.cpu().numpy().astype(np.float64) * self.scale_deg
