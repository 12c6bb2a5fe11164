"""The DDPG agent's networks: an MLP over one flat parameter, the actor and critic built from it,
the soft target update, and the floating-point mode the update runs in.

The update that trains them is plain autograd (`loss.backward()`); what can differ is who forms
an MLP's own backward pass. With ``backward="autograd"`` (the reference) autograd differentiates
the forward's operations one by one. With ``backward="manual"`` (the default) the whole MLP is one
autograd node whose backward is written out by the chain rule (`_ManualBackward`). The two agree
to float rounding (tests/test_ddpg.py); the manual pass is the default because it reproduces the
runs made with it to the bit (autograd's kernels round differently), and it is a few percent
faster (benchmarks/bench_ddpg.py). A variant that composes the networks differently (twin
critics, another loss) needs no new derivative; one that changes the MLP itself (another
activation, a normalisation layer) runs with ``backward="autograd"`` until its derivative is
added to `_ManualBackward`.
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Iterable, Iterator

import numpy as np
import torch
from torch import nn

__all__ = [
    "ACTORS",
    "BACKWARDS",
    "MLP",
    "Critic",
    "UserSetActor",
    "actor_action",
    "flush_denormals",
    "frozen",
    "make_actor",
    "polyak_update",
    "start_worker_threads_flushing_denormals",
]

BACKWARDS = ("manual", "autograd")
"""Who computes an MLP's backward pass: its hand-written chain rule, or autograd."""

Layers = list[tuple[torch.Tensor, torch.Tensor]]

# ReLU's own backward kernel (what autograd runs for it): passes the gradient where the output > 0.
_relu_backward = torch.ops.aten.threshold_backward


class MLP(nn.Module):
    """Fully connected layers with ReLU between them, over one flat parameter.

    Every weight and bias lives in one flat parameter, `flat` (the layers' tensors are views of
    it), so that Adam and the soft update handle one tensor per network, not two per layer.
    The layers are initialised as `torch.nn.Linear` initialises them.

    Parameters
    ----------
    sizes : sequence of int
        Input size, hidden sizes and output size.
    sigmoid_output : bool
        Squash the output into (0, 1) (the actor); a linear output otherwise (the critic).
    backward : {"manual", "autograd"}
        Who differentiates the network (see the module's docstring); the outputs are the same.
    """

    def __init__(
        self, sizes: Iterable[int], *, sigmoid_output: bool = False, backward: str = "manual"
    ) -> None:
        super().__init__()
        if backward not in BACKWARDS:
            raise ValueError(f"backward = {backward!r}; allowed: {', '.join(BACKWARDS)}")
        layers = [nn.Linear(n_in, n_out) for n_in, n_out in itertools.pairwise(list(sizes))]
        self.shapes = [(layer.out_features, layer.in_features) for layer in layers]
        self.flat = nn.Parameter(
            torch.cat([p.detach().reshape(-1) for layer in layers for p in layer.parameters()])
        )
        self.sigmoid_output = sigmoid_output
        self.backward = backward
        self._split_sizes = [n for out, inp in self.shapes for n in (out * inp, out)]
        self._views: tuple[int, Layers] | None = None

    @property
    def input_size(self) -> int:
        return self.shapes[0][1]

    @property
    def output_size(self) -> int:
        return self.shapes[-1][0]

    def layers(self, flat: torch.Tensor) -> Layers:
        """(weight, bias) of each layer as views of `flat` (the parameter or its gradient)."""
        pieces = flat.split(self._split_sizes)
        return [
            (pieces[2 * i].view(shape), pieces[2 * i + 1]) for i, shape in enumerate(self.shapes)
        ]

    def _parameter_layers(self) -> Layers:
        """`layers` of `flat` outside autograd, cached until `flat` moves."""
        if self._views is None or self._views[0] != self.flat.data_ptr():
            with torch.no_grad():
                self._views = (self.flat.data_ptr(), self.layers(self.flat))
        return self._views[1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        differentiated = torch.is_grad_enabled() and (x.requires_grad or self.flat.requires_grad)
        if not differentiated:
            return _forward(x, self._parameter_layers(), self.sigmoid_output)
        if self.backward == "manual":
            return _ManualBackward.apply(x, self.flat, self)
        return _forward(x, self.layers(self.flat), self.sigmoid_output)


def _forward(x: torch.Tensor, layers: Layers, sigmoid_output: bool, kept: list | None = None):
    """The MLP's output; with a list `kept`, also append each layer's input to it."""
    last = len(layers) - 1
    for i, (weight, bias) in enumerate(layers):
        if kept is not None:
            kept.append(x)
        x = torch.addmm(bias, x, weight.t())
        if i < last:
            x = x.relu_()  # in place on the fresh product, which nothing else holds
    return torch.sigmoid(x) if sigmoid_output else x


class _ManualBackward(torch.autograd.Function):
    """An `MLP` as one autograd node, its backward pass written out by the chain rule.

    For a layer y = x W^T + b: dL/dW = delta^T x, dL/db = sum_i delta_i, dL/dx = delta W; a ReLU
    passes delta where its output is positive, the sigmoid multiplies it by s (1 - s). Only the
    gradients autograd asks for are formed: no dL/dx for a batch of observations, no dL/dW for a
    `frozen` network.
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor, flat: torch.Tensor, net: MLP) -> torch.Tensor:
        kept: list[torch.Tensor] = []
        output = _forward(x, net._parameter_layers(), net.sigmoid_output, kept)
        ctx.net, ctx.kept = net, kept
        ctx.save_for_backward(flat, output)  # an in-place change of either is then an error
        return output

    @staticmethod
    def backward(ctx, grad_output: torch.Tensor):
        need_input, need_parameters, _ = ctx.needs_input_grad
        _, output = ctx.saved_tensors  # checks that the parameter is unchanged since the forward
        net, kept = ctx.net, ctx.kept
        ctx.kept = None  # the activations go now, not with the graph (no retain_graph here)
        layers = net._parameter_layers()
        grad_flat = torch.empty_like(net.flat) if need_parameters else None
        grads = net.layers(grad_flat) if need_parameters else None
        grad_input = None
        delta = grad_output
        if net.sigmoid_output:
            delta = delta * output * (1.0 - output)  # d sigmoid(z)/dz = s (1 - s)
        for i in range(len(layers) - 1, -1, -1):
            weight, layer_input = layers[i][0], kept[i]
            if grads is not None:
                weight_grad, bias_grad = grads[i]
                torch.mm(delta.t(), layer_input, out=weight_grad)
                torch.sum(delta, dim=0, out=bias_grad)
            if i > 0:
                delta = _relu_backward(torch.mm(delta, weight), layer_input, 0.0)
            elif need_input:
                grad_input = torch.mm(delta, weight)
        return grad_input, grad_flat, None


def make_actor(
    observation_size: int, action_size: int, hidden_sizes, backward="manual", architecture="mlp"
) -> nn.Module:
    """mu(s; theta^mu): the state's entries in, 3 + 2K actions in [0, 1] out (sigmoid); the
    paper's MLP, or with ``architecture="user-set"`` a `UserSetActor` (its width is the first
    hidden size)."""
    if architecture == "user-set":
        return UserSetActor(observation_size, action_size, hidden_sizes)
    if architecture != "mlp":
        raise ValueError(f"architecture = {architecture!r}; allowed: {', '.join(ACTORS)}")
    return MLP(
        [observation_size, *hidden_sizes, action_size], sigmoid_output=True, backward=backward
    )


ACTORS = ("mlp", "user-set")
"""The actor's architecture: the paper's MLP, or `UserSetActor` (the general observation only)."""


class UserSetActor(nn.Module):
    """mu(s) for the general observation, equivariant in the users (Deep Sets, Zaheer et al.
    2017): the same network reads each user, and renumbering the users renumbers the powers and
    CPU frequencies and leaves the UAV's step unchanged, for any weights.

    Each user's entries (its position relative to the UAV, last secrecy rate, data left) with the
    shared ones (the UAV, the eavesdropper, the jammer, time and energy left) go through one
    encoder; the mean and the maximum of the users' codes summarise the layout; a motion head
    reads the summary and the shared entries, a user head each user's code with them. Trained
    by autograd (`backward` is accepted for `make_actor`'s signature only).
    """

    def __init__(self, observation_size: int, action_size: int, hidden_sizes, backward="autograd"):
        super().__init__()
        from drl.env import ActionSlices, GeneralObservationSlices

        k = GeneralObservationSlices.num_users(observation_size)
        obs, act = GeneralObservationSlices.of(k), ActionSlices.of(k)
        if act.size != action_size:
            raise ValueError(f"action_size = {action_size}; K = {k} users need {act.size}")
        width = int(hidden_sizes[0]) if hidden_sizes else 128
        self.num_users = k
        self._sizes = (observation_size, action_size)
        shared = [obs.uav, obs.eavesdropper, obs.jammer, obs.time_left, obs.energy]
        self.register_buffer(
            "shared_index", torch.cat([torch.arange(s.start, s.stop) for s in shared])
        )
        users = torch.arange(k)
        self.register_buffer(
            "user_index",
            torch.stack(
                [obs.users.start + 2 * users, obs.users.start + 2 * users + 1,
                 obs.secrecy.start + users, obs.remaining.start + users],
                dim=1,
            ),
        )  # fmt: skip
        n_shared = len(self.shared_index)

        def mlp(*sizes):
            layers = []
            for n_in, n_out in itertools.pairwise(sizes):
                layers += [nn.Linear(n_in, n_out), nn.ReLU()]
            return nn.Sequential(*layers[:-1])

        self.encoder = mlp(4 + n_shared, width, width, width)
        self.motion_head = mlp(2 * width + n_shared, width, width, 3)
        self.user_head = mlp(3 * width + n_shared, width, width, 2)

    @property
    def input_size(self) -> int:
        return self._sizes[0]

    @property
    def output_size(self) -> int:
        return self._sizes[1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        batch, k = x.shape[0], self.num_users
        shared = x[:, self.shared_index]
        users = x[:, self.user_index]  # (B, K, 4)
        shared_k = shared.unsqueeze(1).expand(batch, k, shared.shape[1])
        codes = self.encoder(torch.cat([users, shared_k], dim=2))  # (B, K, W)
        summary = torch.cat([codes.mean(dim=1), codes.amax(dim=1)], dim=1)
        motion = self.motion_head(torch.cat([summary, shared], dim=1))
        per_user = self.user_head(
            torch.cat([codes, summary.unsqueeze(1).expand(batch, k, summary.shape[1]), shared_k],
                      dim=2)
        )  # fmt: skip
        # The action's order: motion, every user's power, every user's CPU frequency.
        return torch.sigmoid(torch.cat([motion, per_user[..., 0], per_user[..., 1]], dim=1))


class Critic(nn.Module):
    """Q(s, a; theta^Q): the state and the action, 4K + 16 entries, in; one value out."""

    def __init__(self, observation_size: int, action_size: int, hidden_sizes, backward="manual"):
        super().__init__()
        self.net = MLP([observation_size + action_size, *hidden_sizes, 1], backward=backward)

    def forward(self, observations: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([observations, actions], dim=1))


@torch.no_grad()
def actor_action(actor: MLP, observation: np.ndarray, device) -> np.ndarray:
    """mu(s) for one observation: the greedy action, float32 in [0, 1]."""
    state = torch.as_tensor(observation, dtype=torch.float32, device=device).unsqueeze(0)
    return actor(state)[0].cpu().numpy()


def polyak_update(params: Iterable[torch.Tensor], target_params: Iterable[torch.Tensor], tau):
    """Soft update theta' <- tau theta + (1 - tau) theta', eqs. (40a) (target critic
    weight) and (40b) (target actor weight)."""
    with torch.no_grad():
        for param, target in zip(params, target_params, strict=True):
            target.lerp_(param, tau)


@contextlib.contextmanager
def frozen(*modules: nn.Module) -> Iterator[None]:
    """No gradient for the modules' parameters inside the block (inputs still get theirs)."""
    for module in modules:
        module.requires_grad_(False)
    try:
        yield
    finally:
        for module in modules:
            module.requires_grad_(True)


@contextlib.contextmanager
def flush_denormals() -> Iterator[None]:
    """Treat subnormal floats as zero inside the block (this thread), then restore the default.

    Adam's moment estimates of weights whose gradient is zero (a dead ReLU) decay towards zero
    and become subnormal, which the CPU computes on a slow path: measured, Adam's fused kernel
    took 10x longer. Flushing them changes values below 1.2e-38 only. The environment's physics
    runs outside the block, in full IEEE arithmetic. (Autograd runs a CPU backward pass on the
    calling thread, so the update's backward flushes too.)
    """
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


def start_worker_threads_flushing_denormals() -> None:
    """Start torch's intra-op worker threads with subnormals flushed, for good.

    `flush_denormals` sets the calling thread only, but a new thread takes its floating-point
    mode from the thread that starts it, and torch starts its workers at the first parallel
    operation of the process and keeps them. Started here, inside the flush, they flush from
    then on (they run torch's kernels only; numpy's physics stays on the calling thread).
    Where the workers already run, this changes nothing: with two threads their share of the
    update then stays on the slow path (measured: 3.8 ms rising to 5.1 ms per update).
    """
    with flush_denormals():
        torch.ones(1 << 17).mul_(2.0)  # large enough to be split over the threads
