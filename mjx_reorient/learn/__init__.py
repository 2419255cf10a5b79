"""Learning: the Path Cost Estimator (stage I), the Reorientation Pose Planner (stages II, III).

Layout (each module imports only from below it; the solver imports only :mod:`.infer`):

* :mod:`.config`: frozen dataclass configs of every stage and the ``small`` / ``full`` presets;
* :mod:`.run`: the run folder (resolved config, TensorBoard + CSV logs, plots, progress bars);
* :mod:`.checkpoint`: Orbax checkpoints ``ckpt/<stage>/<step:012d>/`` with the network config;
* :mod:`.pce`: the PCE MLP, its jitted training epoch, ``train_pce`` and ``eval_pce``;
* :mod:`.train`: the driver, stages I -> II -> III;
* :mod:`.sweep`: hyperparameter sweeps, several configurations at once with ``jax.vmap``;
* :mod:`.export` / :mod:`.infer`: the exported model (``model.json`` + ``weights.npz``) and its
  numpy-only loader, which the solver uses without JAX.

Nothing is imported here, so that ``import mjx_reorient.learn.infer`` stays free of JAX.
"""
