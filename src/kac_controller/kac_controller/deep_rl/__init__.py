"""A general-purpose deep RL baseline in pure numpy: (Double) DQN.

The agent implements the project's :class:`~kac_controller.interface.Controller` protocol and
is meant to be given the same online budget (e.g. 5,000 steps) as the kernel actor-critic.

Modules (each piece usable and tested on its own):

* ``networks``   :class:`MLP` fully connected network, tanh or ReLU hidden layers, linear
                 output, He / Glorot init, manual backprop. All weights live in one flat
                 vector (the layer matrices are views), so the optimiser, gradient clipping
                 and target updates are single vector operations. :func:`huber` Huber loss
                 and its derivative.
* ``optim``      :class:`Adam` (Kingma & Ba 2015) on a flat parameter vector; global-norm
                 gradient clipping; Polyak averaging of a target network.
* ``replay``     :class:`ReplayBuffer` preallocated ring buffer of transitions, uniform sampling.
* ``configs``    :class:`DQNConfig`: frozen hyper-parameters
                 declared with :func:`kac_ros_common.schema.setting` (description, unit,
                 range, runtime flag), validated on construction; ``specs_of(DQNConfig,
                 "dqn")`` of :mod:`kac_ros_common.schema` lists them.
* ``agent_base`` the agent's plumbing: action set, act/observe, n-step queue,
                 warm-up and update loop, train/eval mode, ``state_dict`` /
                 ``load_state_dict`` (a restarted agent continues bit-for-bit; plain arrays
                 only, so the project's .npz persistence works).
* ``dqn``        :class:`DQNAgent` Double DQN (van Hasselt et al. 2016) with a target network
                 (soft Polyak or periodic hard update), Huber loss, global-norm gradient
                 clipping, epsilon-greedy with a linear decay over the online steps, learning
                 after a warm-up, optional n-step returns.
* ``actions``    :func:`tunnel_actions` (fan counts 0..32) and :data:`CRAWLER_ACTIONS`.

The agent is built as ``DQNAgent(state_dim, actions, config)`` where ``actions[i]`` is the
``applied`` vector of action index ``i``.

No rclpy, no torch: numpy only.
"""
from .actions import CRAWLER_ACTIONS, tunnel_actions
from .configs import DQNConfig
from .dqn import DQNAgent
from .networks import MLP, huber
from .optim import Adam
from .replay import ReplayBuffer

__all__ = [
    "MLP",
    "Adam",
    "huber",
    "ReplayBuffer",
    "DQNConfig",
    "DQNAgent",
    "tunnel_actions",
    "CRAWLER_ACTIONS",
]
