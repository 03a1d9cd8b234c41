"""The MJX side of a task, made when it is first needed: a run in C MuJoCo
(``run.backend=native``) then never imports ``mujoco.mjx`` (about a second of start-up, and
its messages about a missing Warp)."""

from __future__ import annotations

__all__ = ["LazyMjx", "mjx_side"]


class LazyMjx:
    """For a task class: its MJX model (``mjx_model``, ``env.impl``) and the empty data it
    resets from (``_data0``), built on first use, so that a run in C MuJoCo
    (``run.backend=native``) never imports ``mujoco.mjx`` (about a second, and its messages
    about a missing Warp). Both can be replaced (benchmarks swap in a Warp model). Needs
    ``self.mj_model`` and ``self.config.impl``; ``env.impl=warp`` is built at once
    (:meth:`_check_impl`), so a missing ``warp-lang`` is refused when the task is made."""

    _mjx_model_ = None
    _data0_ = None

    def prepare_mjx(self) -> None:
        """Build the MJX model and data now: ``pi2jax.batch.backend_task`` calls it for the
        MJX backend, so that they are built before, not while, the trainer's programs are
        traced."""
        _ = self._data0

    def _check_impl(self) -> None:
        if self.config.impl != "jax":
            _ = self.mjx_model

    @property
    def mjx_model(self):
        if self._mjx_model_ is None:
            import jax

            from . import hand_mjx

            with jax.ensure_compile_time_eval():  # concrete arrays, also when first read inside a trace
                self._mjx_model_ = hand_mjx.put_model(self.mj_model, self.config.impl)
        return self._mjx_model_

    @mjx_model.setter
    def mjx_model(self, value) -> None:
        self._mjx_model_ = value

    @property
    def _data0(self):
        if self._data0_ is None:
            import jax
            from mujoco import mjx

            model = self.mjx_model
            with jax.ensure_compile_time_eval():
                self._data0_ = mjx.make_data(model)
        return self._data0_

    @_data0.setter
    def _data0(self, value) -> None:
        self._data0_ = value


def mjx_side():
    """:mod:`envs.hand_mjx`, imported when an MJX rollout is first traced."""
    from . import hand_mjx

    return hand_mjx
