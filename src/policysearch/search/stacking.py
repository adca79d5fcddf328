"""Stacks: a setting's repetitions of one optimizer, their states held as stacked ``(R, ...)`` arrays
while the runner advances them in lock-step (``experiments.jobs.advance``). An optimizer class
offers one through ``stacked(optimizers)`` (None where it would not give each optimizer's own
numbers bit for bit); its ``ask`` and ``tell`` then do for all rows at once what each optimizer's
``ask`` and ``tell`` do, without each one's dozens of small numpy calls and checks an iteration.

Rows index the optimizers. Between ``release``s the optimizers are stale, unless their stopping
rules are on: those read an optimizer's state every generation, so each row told is written
back (as views of the new arrays) before its ``_told``. A row whose returns or new state are not
finite is left as it was (``tell`` says which): release it and let its own ``tell`` raise or
apply its penalty.
"""

from __future__ import annotations

import numpy as np

from policysearch._validation import all_finite


def draw_normals(rngs: list, shape: tuple) -> np.ndarray:
    """``(len(rngs), *shape)`` standard normals, row ``i`` the draws of ``rngs[i].standard_normal(shape)``."""
    z = np.empty((len(rngs), *shape))
    for out, rng in zip(z, rngs):
        rng.standard_normal(out=out)  # fills in C order: the draws of standard_normal(shape)
    return z


class OptimizerStack:
    """The bookkeeping of every stack (module docstring). A subclass sets ``normals_shape`` (the shape
    of one row's draws) and implements ``_sample(rows, z)`` (the asked samples ``(len(rows), N, d)``;
    rows None: all, in order), ``marginal_stds(rows)`` where its state is not ``stds (R, d)``,
    ``_update(rows, positions, returns)`` (``ok (len(rows),)`` bool, the new state kept by ``_store``;
    positions None: every row, as asked) and ``_write_back(row, optimizer, copy)`` (the row's arrays
    into its optimizer); ``_pending_back`` adds what an asked sample brings besides itself."""

    normals_shape: tuple

    def __init__(self, optimizers: list) -> None:
        self.optimizers, self.config = list(optimizers), optimizers[0].config
        self.size = len(self.optimizers)
        self.live = set(range(self.size))  # rows not released
        self.rules = bool(self.optimizers[0].stopping_enabled)
        self._told = [0] * self.size  # tells since each row's last write-back
        self._asked_at: dict[int, int] = {}  # row -> its place in the last ask
        self._pending: set[int] = set()  # rows asked and not yet told
        self._asked: np.ndarray | None = None

    def ask(self, rows: list[int], rngs: list) -> np.ndarray:
        """Each row's ``ask(rng)`` ``(N, d)``, as one ``(len(rows), N, d)`` array."""
        z = draw_normals(rngs, self.normals_shape)
        self._asked_at, self._pending = {row: i for i, row in enumerate(rows)}, set(rows)
        rows = list(rows)
        self._asked = self._sample(None if rows == list(range(self.size)) else rows, z)
        return self._asked

    def tell(self, rows: list[int], returns: np.ndarray) -> list[bool]:
        """Tell ``rows`` (asked by the last ``ask``) their returns ``(len(rows), N)``; True for each row
        updated, False for one left as it was."""
        positions = [self._asked_at[row] for row in rows]
        every = rows == positions == list(range(self.size))  # every row, as asked: no gathers
        ok = self._update(rows, None if every else positions, returns)
        updated = [rows[i] for i in np.flatnonzero(ok).tolist()]
        for row in updated:
            self._told[row] += 1
        self._pending.difference_update(updated)
        if self.rules:  # each row's rules read its state now: write it back, then let them see the generation
            for i, row in enumerate(rows):
                if ok[i]:
                    self._back(row)
                    self.optimizers[row]._told(returns[i])
        return ok.tolist()

    def _back(self, row: int, copy: bool = False) -> None:
        """The row's state and the tells since its last write-back into its optimizer."""
        opt, told = self.optimizers[row], self._told[row]
        self._write_back(row, opt, copy)
        if told:
            opt.iteration += told
            if not self.rules:
                opt.evaluations += told * self._asked.shape[1]  # what _told counts with the rules off
            self._told[row] = 0

    def release(self, rows=None) -> None:
        """Write the state of ``rows`` (None: every live row) back to their optimizers, as copies,
        and drop them from the stack; a row asked and not told keeps its samples pending, as
        after its own ``ask``."""
        for row in sorted(self.live if rows is None else set(rows) & self.live):
            self._back(row, copy=True)
            if row in self._pending:
                self._pending_back(self.optimizers[row], self._asked_at[row])
                self._pending.discard(row)
            self.live.discard(row)

    def marginal_stds(self, rows) -> np.ndarray:
        """Each row's optimizer's ``std`` ``(len(rows), d)``: a diagonal stack's ``stds`` (others override)."""
        return self.gather(self.stds, rows)

    def _pending_back(self, opt, position: int) -> None:
        """A row asked and not told: its samples back to its optimizer, as its own ``ask`` left them."""
        opt._asked = self._asked[position].copy()

    def _store(self, rows: list[int], positions, ok: np.ndarray, **arrays: np.ndarray) -> list[int]:
        """Keep the new state ``arrays`` (attribute name -> ``(len(rows), ...)``) of the rows updated
        (``ok``): the arrays themselves where every row was, else in place; returns their indices into ``rows``."""
        if positions is None and ok.all():
            for name, new in arrays.items():
                setattr(self, name, new)
            return list(range(len(rows)))
        kept = np.flatnonzero(ok).tolist()
        at = [rows[i] for i in kept]
        for name, new in arrays.items():
            getattr(self, name)[at] = new[kept]
        return kept

    @staticmethod
    def gather(array: np.ndarray, rows: list[int] | None) -> np.ndarray:
        """``array[rows]`` (a copy), or ``array`` itself for rows None (every row)."""
        return array if rows is None else array[rows]

    @staticmethod
    def finite_rows(*arrays: np.ndarray) -> np.ndarray:
        """``(R,)`` bool: which rows of the ``(R, ...)`` arrays are finite throughout (one fast test first)."""
        if all(all_finite(a) for a in arrays):
            return np.ones(arrays[0].shape[0], dtype=bool)
        ok = np.ones(arrays[0].shape[0], dtype=bool)
        for a in arrays:
            ok &= np.isfinite(a).reshape(a.shape[0], -1).all(axis=1)
        return ok
