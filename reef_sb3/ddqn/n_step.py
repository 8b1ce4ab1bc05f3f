"""SB3's n-step replay sampling (``NStepReplayBuffer._get_samples``): the sums in one compiled
pass.

SB3 computes a batch's n-step returns with about twenty NumPy calls on ``(batch, n)`` arrays
(~90 µs for a batch of 64, more than the gradient step of a 2 × 128 network); this kernel
(:func:`n_step_sums`) computes the same returns, dones and discounts, bitwise, in one pass,
and the callers gather the rows it names with NumPy. For each sampled row ``b`` of env column
``e`` it follows SB3:

- the transition at ``pos - 1`` ends the data: while sampling it counts as truncated unless
  it is done, so no sum runs on into the oldest transitions;
- ``k*``, the first of the ``n`` steps from ``b`` (wrapping around the buffer) that is done or
  truncated, else ``n - 1``; the return is ``sum_{k <= k*} gamma^k r_{b+k}`` in float32
  (``r * gamma^k`` rounded, then summed as NumPy's pairwise reduction does), the bootstrap
  discount ``gamma^(k* + 1)``, and the next observation and
  done (a done that is not a time-out) of step ``b + k*``.

``gamma`` enters through :func:`discount_tables`, computed by NumPy exactly as SB3 does.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["MAX_N_STEPS", "discount_tables", "n_step_sums"]


def discount_tables(gamma: float, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """``(gamma^k for k < n, gamma^m for 1 <= m <= n)``, float32, with SB3's expressions:
    the reward discounts and the bootstrap discounts by number of steps summed."""
    rewards = gamma ** np.arange(n_steps, dtype=np.float32).reshape(1, -1)
    bootstrap = gamma ** np.arange(1, n_steps + 1).reshape(-1, 1).astype(np.float32)
    return rewards.reshape(-1), bootstrap.reshape(-1)


MAX_N_STEPS = 128
"""The largest ``n_steps`` :func:`n_step_sums` sums as NumPy does (its pairwise block)."""


@njit(cache=True)
def _numpy_sum(a: np.ndarray) -> np.float32:
    """``a.sum()`` of a float32 vector of at most 128 entries, bitwise as NumPy's pairwise
    summation adds one block: in order below 8 entries, else eight running sums of every
    eighth entry, combined as a tree, then the remainder in order."""
    n = a.shape[0]
    if n < 8:
        res = np.float32(0.0)
        for i in range(n):
            res += a[i]
        return res
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    whole = n - n % 8
    for i in range(8, whole, 8):
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(whole, n):
        res += a[i]
    return res


@njit(cache=True)
def n_step_sums(
    rows: np.ndarray,
    cols: np.ndarray,
    last_valid: int,
    rewards: np.ndarray,
    dones: np.ndarray,
    timeouts: np.ndarray,
    reward_discounts: np.ndarray,
    bootstrap_discounts: np.ndarray,
    last_out: np.ndarray,
    returns_out: np.ndarray,
    dones_out: np.ndarray,
    discounts_out: np.ndarray,
) -> None:
    """The n-step returns, dones and bootstrap discounts of rows ``rows`` (M,) in env columns
    ``cols`` (M,) of an SB3 replay buffer's arrays (module docstring), and the row of each
    sample's last step, ``b + k*`` (wrapped), whose next observation the sample bootstraps from.

    The observation, next-observation and action rows are left to the caller: NumPy's gathers
    of them (``observations[rows, cols]``, ``next_observations[last_out, cols]``,
    ``actions[rows, cols]``) are faster than a row-by-row copy here (random rows of large
    arrays: more loads in flight).

    :param last_valid: the buffer's row ``pos - 1`` (``buffer_size - 1`` when ``pos`` is 0).
    :param rewards: ``(buffer_size, n_envs)`` float32, also ``dones`` and ``timeouts``.
    :param reward_discounts: ``bootstrap_discounts``: the tables of :func:`discount_tables`
        (``n_steps`` at most :data:`MAX_N_STEPS`).
    :param last_out: ``(M,)`` int64: the rows of the last steps.
    :param returns_out: ``(M, 1)`` float32, also ``dones_out`` and ``discounts_out``.
    """
    size = rewards.shape[0]
    n = reward_discounts.shape[0]
    one, zero = np.float32(1.0), np.float32(0.0)
    terms = np.empty(n, dtype=np.float32)
    for j in range(rows.shape[0]):
        b, e = rows[j], cols[j]
        last = n - 1
        for k in range(n):
            i = (b + k) % size
            ends = dones[i, e] != 0 or timeouts[i, e] != 0
            if i == last_valid and dones[i, e] == 0:
                ends = True
            if ends:
                last = k
                break
        for k in range(n):  # SB3's (r * gamma^k) * mask
            term = rewards[(b + k) % size, e] * reward_discounts[k]
            terms[k] = term * (one if k <= last else zero)
        returns_out[j, 0] = _numpy_sum(terms)
        discounts_out[j, 0] = bootstrap_discounts[last]
        i = (b + last) % size
        timeout = timeouts[i, e]
        if i == last_valid and dones[i, e] == 0:
            timeout = one
        dones_out[j, 0] = dones[i, e] * (one - timeout)
        last_out[j] = i
