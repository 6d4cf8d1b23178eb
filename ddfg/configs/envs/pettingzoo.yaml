# Any PettingZoo ParallelEnv (or a Gymnasium tuple-space env, lbforaging-like) from a
# factory function; env.kwargs go to it, env.kwargs.adapter to BatchParallelEnv.
env:
  name: pettingzoo
  factory: null              # "package.module:function" (required)
