"""DeepMind's ``dm_env`` interface to the suite, loadable the dm_control way.

Each level's Gymnasium environment (``LowLevel-v0``, ``HighLevel-v0``) as a
``dm_env.Environment``, for Acme, dm-robotics and other users of DeepMind's stack::

    import trajslam_bench.dm as dm

    env = dm.load("low", "landmarks-30", task_kwargs={"random": 12})
    timestep = env.reset()
    while not timestep.last():
        timestep = env.step(policy(timestep.observation))

The numbers are the Gymnasium environment's: the same observations and rewards for the
same actions, and the same episodes for the same seed (``random=s`` starts where
``reset(seed=s)`` starts, and later resets follow the Gymnasium environment's ``reset()``
sequence). Episode ends map to ``dm_env``'s: *terminated* gives a ``LAST`` step with
discount 0.0, *truncated* one with discount 1.0.

What comes from DeepMind's packages:

* ``dm_env``: the ``Environment`` interface, ``TimeStep``/``StepType``
  (``restart``/``transition``/``termination``/``truncation``) and the ``specs``
  (``BoundedArray`` for every observation entry and the action, with the Gymnasium
  spaces' shapes, dtypes and bounds); its ``test_utils.EnvironmentTestMixin`` checks the
  conformance in the tests.
* ``dm_control``: the ``suite.load(domain_name, task_name, task_kwargs,
  environment_kwargs)`` convention (:func:`load`, :data:`ALL_TASKS`, the ``random``
  task argument as an int seed or a ``numpy.random.RandomState``), and
  ``rl.control.flatten_observation`` for ``environment_kwargs={"flat_observation": True}``.
  dm_control's own ``rl.control.Environment`` is not used: it steps a ``Physics`` a fixed
  number of substeps per action, whereas one step here is a whole trajectory through
  physics, filter and mapper. dm_control's action wrappers
  (``suite.wrappers.action_scale``, ``action_noise``) apply to these environments as they are.
"""

from trajslam_bench.dm.environment import Environment, box_spec
from trajslam_bench.dm.suite import ALL_TASKS, LEVELS, load, seed_from_random

__all__ = ["Environment", "load", "ALL_TASKS", "LEVELS", "seed_from_random", "box_spec"]
