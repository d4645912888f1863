"""The independent truth the gym_sim tests compare with: Gymnasium's own trajectory."""
import gymnasium as gym
import numpy as np



def env_seed(seed: int, env_episode: int) -> int:
    """The documented seed of env episode j (docs/gym_plant.md), computed here from its
    definition rather than taken from gym_sim."""
    return int(np.random.SeedSequence([seed, env_episode]).generate_state(1, np.uint64)[0])

def gym_reference(env_id, seed, actions, **make_kwargs):
    """What Gymnasium itself gives for ``actions`` from a plant reset with ``seed``, with the
    plant's episode rule: after a terminated or truncated state the next action is not
    applied, the env is reset with env_seed(seed, j) for env episode j instead. Each state:
    (observation as float64, reward, terminated, truncated, env_episode, env_step, env_return)."""
    env = gym.make(env_id, **make_kwargs)
    j, i, ret = 0, 0, 0.0
    obs, _ = env.reset(seed=env_seed(seed, 0))
    out = [(np.asarray(obs, np.float64).ravel(), 0.0, False, False, 0, 0, 0.0)]
    for a in actions:
        if out[-1][2] or out[-1][3]:
            j, i, ret = j + 1, 0, 0.0
            obs, _ = env.reset(seed=env_seed(seed, j))
            out.append((np.asarray(obs, np.float64).ravel(), 0.0, False, False, j, 0, 0.0))
            continue
        obs, r, term, trunc, _ = env.step(a)
        i, ret = i + 1, ret + float(r)
        out.append((np.asarray(obs, np.float64).ravel(), float(r), bool(term), bool(trunc), j,
                    i, ret))
    env.close()
    return out
