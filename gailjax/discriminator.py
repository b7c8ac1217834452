"""The GAIL discriminator: a small flax MLP trained full-batch with Adam inside one ``lax.scan``.

Architecture (the paper's section 6.3, as its code builds it)::

    Dense(32, relu) -> Dense(32) -> LeakyReLU(0.05) -> Dropout(0.2) -> Dense(1, sigmoid)

``D(x)`` is the probability that ``x = [state, action (, cost)]`` comes from the expert. The loss
is binary cross-entropy with expert rows labelled 1 and generator rows labelled 0:

    L = mean_{x in expert} -log D(x)  +  mean_{x in generator} -log(1 - D(x))

computed on logits (``optax.sigmoid_binary_cross_entropy``) for stability. Padded rows carry a
mask and count for nothing, so a data set growing inside a fixed-size buffer never recompiles.
Dropout is active only in training. Pure functions: :func:`init`, :func:`train`,
:func:`prob_expert`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

LEARNING_RATE = 1e-3


class DiscriminatorNet(nn.Module):
    hidden: int = 32
    leaky_slope: float = 0.05
    dropout_rate: float = 0.2

    @nn.compact
    def __call__(self, x: jax.Array, *, training: bool) -> jax.Array:
        """Logit of ``D(x)`` for one row or a batch."""
        x = nn.relu(nn.Dense(self.hidden)(x))
        x = nn.leaky_relu(nn.Dense(self.hidden)(x), negative_slope=self.leaky_slope)
        x = nn.Dropout(self.dropout_rate, deterministic=not training)(x)
        return nn.Dense(1)(x)[..., 0]


NET = DiscriminatorNet()
OPTIMIZER = optax.adam(LEARNING_RATE)


class DiscState(NamedTuple):
    params: Any
    opt_state: Any


class DiscMetrics(NamedTuple):
    loss_first: jax.Array  # training loss at the first step
    loss_last: jax.Array  # training loss at the last step
    accuracy: jax.Array  # on the training rows, D > 0.5 for expert and < 0.5 for generator


def init(key: jax.Array, input_dim: int) -> DiscState:
    """A fresh discriminator for inputs of ``input_dim`` features."""
    params = NET.init(key, jnp.zeros((1, input_dim), jnp.float32), training=False)
    return DiscState(params=params, opt_state=OPTIMIZER.init(params))


def bce_loss(params, expert_x, expert_mask, gen_x, gen_mask, key) -> jax.Array:
    """The masked BCE above, with dropout drawn from ``key``."""
    key_e, key_g = jax.random.split(key)
    logit_e = NET.apply(params, expert_x, training=True, rngs={"dropout": key_e})
    logit_g = NET.apply(params, gen_x, training=True, rngs={"dropout": key_g})
    loss_e = optax.sigmoid_binary_cross_entropy(logit_e, jnp.ones_like(logit_e))
    loss_g = optax.sigmoid_binary_cross_entropy(logit_g, jnp.zeros_like(logit_g))
    return _masked_mean(loss_e, expert_mask) + _masked_mean(loss_g, gen_mask)


def train(
    state: DiscState,
    expert_x: jax.Array,
    expert_mask: jax.Array,
    gen_x: jax.Array,
    gen_mask: jax.Array,
    key: jax.Array,
    steps: int,
) -> tuple[DiscState, DiscMetrics]:
    """``steps`` full-batch Adam steps (one ``lax.scan``); jittable with ``steps`` static."""

    def step(carry, key_step):
        params, opt_state = carry
        loss, grads = jax.value_and_grad(bce_loss)(
            params, expert_x, expert_mask, gen_x, gen_mask, key_step
        )
        updates, opt_state = OPTIMIZER.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), loss

    (params, opt_state), losses = jax.lax.scan(
        step, (state.params, state.opt_state), jax.random.split(key, steps)
    )
    p_e = prob_expert(params, expert_x)
    p_g = prob_expert(params, gen_x)
    correct = _masked_mean((p_e > 0.5).astype(jnp.float32), expert_mask) + _masked_mean(
        (p_g < 0.5).astype(jnp.float32), gen_mask
    )
    metrics = DiscMetrics(loss_first=losses[0], loss_last=losses[-1], accuracy=correct / 2)
    return DiscState(params, opt_state), metrics


def prob_expert(params, x: jax.Array) -> jax.Array:
    """``D(x)``: the probability that each row is expert data (dropout off)."""
    return jax.nn.sigmoid(NET.apply(params, x, training=False))


def _masked_mean(values: jax.Array, mask: jax.Array) -> jax.Array:
    weight = mask.astype(jnp.float32)
    return jnp.sum(values * weight) / jnp.maximum(weight.sum(), 1.0)
