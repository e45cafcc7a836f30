"""
The classifier of the IC output (Sec. II): an MLP with ``|S^IC| / 2`` hidden units, Eq. (10).

The input is the Eq. (9) channel softmax of ``S^IC`` (``I * K`` values), standardized with the
training mean and standard deviation; one hidden layer of ``I * K // 2`` tanh units; ``K``
outputs whose softmax is the posterior over the trained angles (Eq. 10 takes its maximum as
the decision). Trained with torch (cross-entropy on one-hot or soft targets, Adam); the weights
are plain arrays, so a model file holds no code.
"""

from collections.abc import Callable
from dataclasses import dataclass

from binaural_ssl.errors import ParameterError
import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class MLPWeights:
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

    input_mean: npt.NDArray[np.float32]
    input_std: npt.NDArray[np.float32]
    w1: npt.NDArray[np.float32]
    b1: npt.NDArray[np.float32]
    w2: npt.NDArray[np.float32]
    b2: npt.NDArray[np.float32]

    def arrays(self) -> dict[str, npt.NDArray[np.float32]]:
        """Return the arrays by name (for the model file)."""
        return {f'mlp_{name}': getattr(self, name)
                for name in ('input_mean', 'input_std', 'w1', 'b1', 'w2', 'b2')}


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
    import torch

    x = np.asarray(inputs, dtype=np.float32).reshape(len(inputs), -1)
    y = np.asarray(targets, dtype=np.float32)
    dev = resolve_device(device)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)   # a tiny net: more threads only contend on a shared machine
    try:
        return _train(torch, x, y, dev, seed=seed, epochs=epochs, batch_size=batch_size,
                      learning_rate=learning_rate, weight_decay=weight_decay,
                      progress=progress)
    finally:
        torch.set_num_threads(threads)


def _train(torch, x, y, dev, *, seed, epochs, batch_size, learning_rate, weight_decay,
           progress) -> MLPWeights:
    mean = x.mean(axis=0)
    std = x.std(axis=0) + 1e-6
    gen = torch.Generator().manual_seed(int(seed))
    torch.manual_seed(int(seed))
    net = _build(x.shape[1], max(1, x.shape[1] // 2), y.shape[1]).to(dev)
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
            logits = net(xt[idx])
            loss = torch.sum(-yt[idx] * torch.log_softmax(logits, dim=1), dim=1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        sched.step()
        if progress is not None and (epoch % 10 == 0 or epoch == epochs - 1):
            with torch.no_grad():
                acc = float((net(xt).argmax(1) == yt.argmax(1)).float().mean())
            progress(f'mlp epoch {epoch + 1}/{epochs}: loss {total / n:.4f}, '
                     f'train accuracy {100 * acc:.1f} %')
    layers = [m for m in net if isinstance(m, torch.nn.Linear)]
    as_np = [p.detach().cpu().numpy().astype(np.float32)
             for lin in layers for p in (lin.weight, lin.bias)]
    return MLPWeights(input_mean=mean.astype(np.float32), input_std=std.astype(np.float32),
                      w1=as_np[0], b1=as_np[1], w2=as_np[2], b2=as_np[3])


class MLPClassifier:
    """Inference with trained ``MLPWeights`` in torch (CPU by default)."""

    def __init__(self, weights: MLPWeights, *, device: str = 'cpu') -> None:
        """Build the torch module from the arrays."""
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
        self.mean = weights.input_mean
        self.std = weights.input_std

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
        x = (np.asarray(inputs, dtype=np.float32).reshape(len(inputs), -1) - self.mean) / self.std
        with torch.no_grad():
            out = torch.softmax(self.net(torch.from_numpy(x).to(self.device)), dim=1)
        return out.cpu().numpy().astype(np.float64)
