"""Bags -> numpy arrays -> the paper's tables (no ROS needed; mcap + mcap_ros2 only).

    from kac_tools.reports import analysis
    ep = analysis.load_episode("results/bags/tunnel_kernel_ac_main/episode_000")
    ep["co_peak"], ep["fans_running"], ep["td_error"]        # one entry per plant step
    analysis.tunnel_metrics(ep)                               # Table 1 columns, last 500 steps

An episode is a dict of equal-length numpy arrays indexed by plant step 0..T (the state after
step t, and the learner status for the state it acted on), plus ``meta`` (the bag's custom_data).
Table 1 statistics use the peak CO of the states of the last ``window`` steps and the energy of
those steps.

Nothing partial or foreign passes as whole: ``load_episode`` keeps only the plant's own episode
and steps and refuses a bag with foreign or conflicting states (``BagRefused``, one line), warns
(``PartialBagWarning``) when steps are missing against the metadata or the planned length, and
the metrics refuse a partial episode (``PartialEpisode``) unless ``allow_partial=True``.
"""
from __future__ import annotations

import csv
import io
import math
import warnings
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from kac_ros_common.topics import AGENT_NODE, STATUS_TYPE
from kac_tools import tasks
from kac_tools.bags.bag import iter_bag, read_metadata, recorded_counts
from kac_tools.reports.task_metrics import (CRAWLER_FIELDS, TUNNEL_FIELDS, PartialEpisode,  # noqa: F401
                                    check_whole, crawler_metrics, gym_metrics, tunnel_metrics)

STATUS_FIELDS = ("reward", "td_error", "value", "critic_solve_time", "window_fill", "learning",
                 "states_rejected", "solve_failures")


class BagRefused(ValueError):
    """A bag the analysis will not use: foreign or conflicting data. The message is one line."""


class PartialBagWarning(UserWarning):
    """A bag loaded with steps missing against its metadata (or its planned length)."""


def _flat(value):
    """A message (native or mcap_ros2-decoded) as nested tuples, for content comparison."""
    names = (value.get_fields_and_field_types() if hasattr(value, "get_fields_and_field_types")
             else getattr(value, "__slots__", None))
    if names is not None and not isinstance(value, (str, bytes)):
        return tuple((n, _flat(getattr(value, n))) for n in names)
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        return tuple(_flat(v) for v in (value.tolist() if hasattr(value, "tolist") else value))
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    return value


#: fields of a plant state that count what the node saw, not what the plant computed: a state
#: republished while its command is awaited may differ from the first copy in these alone
COUNTERS = ("commands_ignored", "commands_rejected", "fail_safe")


def _plant_content(m) -> tuple:
    """A state's content without its :data:`COUNTERS` (what makes two copies one step)."""
    return tuple(x for x in _flat(m) if x[0] not in COUNTERS)


def select_own(states: list, statuses: list, steps: int | None, bag: str = "bag",
               strict: bool = True, plant_episode: int | None = None
               ) -> tuple[dict, dict, list[str]]:
    """Keep the plant's own states and the agent's statuses, keyed by step, from everything a
    bag holds on the state and status topics; refuse what cannot be the plant's.

    The plant's episode is ``plant_episode`` where the bag's metadata records it (the
    orchestrator records the episode its reset of the plant started); then states and statuses
    of any other episode are foreign: dropped, counted and reported in one line, never a
    reason to refuse the plant's own complete episode. In an older bag without it the
    episode is the one of the step-0 states' majority, and foreign states are a refusal. The
    geometry (cells of a tunnel state) is that of the plant's states. Refused, with a one-line
    reason (BagRefused): states of another geometry or beyond the planned ``steps`` in the
    plant's episode, and two different states (or statuses) for one step. A repeat (the plant republishes a
    state it got no command for) is kept once, the first: the plant's counters
    (:data:`COUNTERS`: commands ignored or rejected meanwhile, the fail-safe flag) may differ
    in it, the plant's result may not. With ``strict=False`` foreign
    states are dropped instead and the reasons returned."""
    problems: list[str] = []
    if not states:
        return {}, {}, problems
    episodes = [int(m.episode) for m in states]
    zero = [int(m.episode) for m in states if int(m.step) == 0]
    known = plant_episode is not None
    own = int(plant_episode) if known else max(set(zero or episodes), key=(zero or episodes).count)
    notes: list[str] = []      # foreign data dropped from a bag whose plant episode is known
    other = [m for m in states if int(m.episode) != own] if known else []
    if other:
        notes.append(f"{bag}: {len(other)} foreign state(s) of other episodes on the state "
                     f"topic dropped (the plant's episode is {own}; first: episode "
                     f"{other[0].episode} step {other[0].step})")
        ids = {id(m) for m in other}
        states = [m for m in states if id(m) not in ids]
        if not states:
            raise BagRefused(f"{bag}: no state of the plant's episode {own}")

    def cells(m):
        return len(m.cell_position) if hasattr(m, "cell_position") else None
    own_states = [m for m in states if int(m.episode) == own]
    geometry = max(set(map(cells, own_states)), key=list(map(cells, own_states)).count)
    foreign = [m for m in states if int(m.episode) != own or cells(m) != geometry
               or (steps is not None and int(m.step) > steps)]
    if foreign:
        m = foreign[0]
        if int(m.episode) != own:
            why = f"episode {m.episode}, not the plant's episode {own}"
        elif cells(m) != geometry:
            why = f"{cells(m)} cells, the plant's states have {geometry}"
        else:
            why = f"step {m.step} beyond the episode's {steps} steps"
        problems.append(f"{bag}: {len(foreign)} foreign state(s) on the state topic "
                        f"(first: step {m.step}, {why})")
    kept: dict = {}
    conflicts = 0
    foreign_ids = {id(m) for m in foreign}
    for m in states:
        if id(m) in foreign_ids:
            continue
        step = int(m.step)
        if step in kept:
            if _plant_content(kept[step]) != _plant_content(m):
                conflicts += 1
                if conflicts == 1:
                    first_conflict = step
            continue
        kept[step] = m
    if conflicts:
        problems.append(f"{bag}: {conflicts} duplicate state(s) that differ from the first "
                        f"one of their step (first: step {first_conflict})")
    own_status: dict = {}
    status_conflicts = 0
    foreign_statuses = 0
    for m in statuses:
        step = int(m.step)
        if int(m.episode) != own:
            if known:
                foreign_statuses += 1
            else:
                status_conflicts += 1
            continue
        if step not in kept:
            continue      # its state was not recorded (a truncated bag): nothing to join
        if step in own_status:
            a, b = _flat(own_status[step]), _flat(m)
            # the wall-clock solve time differs between any two statuses; the rest must not
            if tuple(x for x in a if x[0] != "critic_solve_time") != \
                    tuple(x for x in b if x[0] != "critic_solve_time"):
                status_conflicts += 1
            continue
        own_status[step] = m
    if status_conflicts:
        problems.append(f"{bag}: {status_conflicts} learner status(es) for no state of the "
                        "plant's episode, or differing from the first of their step")
    if foreign_statuses:
        notes.append(f"{bag}: {foreign_statuses} learner status(es) of other episodes dropped")
    if problems and strict:
        raise BagRefused(problems[0] if len(problems) == 1 else "; ".join(problems))
    return kept, own_status, notes + problems


def from_publisher(messages: list, node: str, what: str, bag: str, notes: list[str]) -> list:
    """The messages (``bag.BagMessage``) that node ``node`` published, where the bag says who
    sent each (the recorder keeps a channel per publisher: ``kac_tools.bags.bag``).

    A publisher is its DDS GID; its node is the name the graph gave it (a sender first seen
    before the graph named it has a channel without one, and later channels with it). The
    messages of every GID whose node's name is ``node`` are kept (the run's graph check allows
    one); the others are dropped, counted and said in one line appended to ``notes``. A bag
    without publishers (older recordings), or in which no publisher is named ``node`` (a
    remapped node name), is returned as it is: the episode checks of :func:`select_own` then
    judge it alone."""
    nodes: dict[str, str] = {}
    for m in messages:
        if m.publisher_gid and m.publisher_node:
            nodes[m.publisher_gid] = m.publisher_node
    own = {gid for gid, name in nodes.items() if name.rsplit("/", 1)[-1] == node}
    if not own:
        return messages
    kept = [m for m in messages if m.publisher_gid is None or m.publisher_gid in own]
    dropped = len(messages) - len(kept)
    if dropped:
        others = sorted({nodes.get(m.publisher_gid) or f"publisher {m.publisher_gid[:8]}..."
                         for m in messages if m.publisher_gid not in own and m.publisher_gid})
        notes.append(f"{bag}: {dropped} {what} message(s) from other publishers than {node} "
                     f"dropped ({', '.join(others)})")
    return kept


def load_episode(bag_dir: str | Path, with_profiles: bool = True, strict: bool = True) -> dict:
    """One episode bag as arrays. ``with_profiles`` also loads the CO profile (T+1 x cells).

    Only the plant's own episode and steps are kept; a bag with foreign or conflicting
    duplicate states is refused (:class:`BagRefused`, see :func:`select_own`; ``strict=False``
    drops them with a warning). A truncated or damaged bag, or one with steps missing against
    its metadata or its planned length, loads with a :class:`PartialBagWarning` that says how
    many steps are missing; ``ep['partial']`` is then true and the metrics refuse it unless
    asked (``allow_partial``)."""
    bag_dir = Path(bag_dir)
    metadata = read_metadata(bag_dir)
    info = metadata.get("rosbag2_bagfile_information") or {}
    custom = dict(info.get("custom_data") or {})
    planned = int(custom["steps"]) if str(custom.get("steps", "")).isdigit() else None
    topics = _episode_topics(metadata)
    states, statuses, status = [], [], {}
    state_topics, state_types = set(), tasks.state_types()
    for m in iter_bag(bag_dir, topics=topics, status=status):
        if m.type in state_types:
            states.append(m)
            state_topics.add(m.topic)
            state_type = m.type
        elif m.type == STATUS_TYPE:
            statuses.append(m)
    publisher_notes: list[str] = []
    read_states = len(states)                 # before other publishers' are dropped
    if states:
        plant_node = tasks.get(task_of(state_type)).topics.node
        states = from_publisher(states, plant_node, "state", str(bag_dir), publisher_notes)
        statuses = from_publisher(statuses, AGENT_NODE, "learner status", str(bag_dir),
                                  publisher_notes)
    states, statuses = [m.message for m in states], [m.message for m in statuses]
    said = recorded_counts(metadata)
    said_states = sum(n for t, n in said.items() if t in state_topics) if state_topics else \
        sum(n for t, n in said.items() if t.endswith("/state"))
    if not states:
        size = sum(p.stat().st_size for p in bag_dir.glob("*.mcap"))
        what = ("the file is truncated" if status.get("truncated") else
                "the file is damaged" if status.get("damaged") else "none on the state topic")
        raise ValueError(f"{bag_dir}: no plant states readable ({what}; {size} bytes of MCAP; "
                         f"metadata.yaml lists {said_states} state messages"
                         + (f", the episode was planned with {planned} steps" if planned else "")
                         + ")")
    plant_episode = (int(custom["plant_episode"]) if str(custom.get("plant_episode", "")).isdigit()
                     else None)
    kept, own_status, problems = select_own(states, statuses, planned, str(bag_dir), strict,
                                            plant_episode)
    problems = publisher_notes + problems
    for p in problems:
        warnings.warn(p, PartialBagWarning, stacklevel=2)
    ep = episode_arrays(kept, own_status, with_profiles, task=task_of(state_type))
    lost = max(0, said_states - read_states)       # state messages missing against metadata
    expected = planned + 1 if planned is not None else None
    steps = ep["step"]
    holes = int(steps[-1] + 1 - len(steps))         # steps missing inside the range read
    missing = max(holes, (expected - len(steps)) if expected is not None else 0)
    partial = bool(status.get("truncated") or status.get("damaged") or missing > 0 or lost > 0)
    if partial:
        why = [w for w, on in (("truncated", status.get("truncated")),
                               ("damaged", status.get("damaged"))) if on]
        text = f"{bag_dir}: partial episode{' (' + ', '.join(why) + ')' if why else ''}: " \
               f"{len(steps)} steps read"
        if expected is not None:
            text += f", {missing} of the planned {expected} missing"
        elif holes:
            text += f", {holes} missing inside steps 0..{steps[-1]}"
        if said_states:
            text += f"; {lost} of the {said_states} state messages in metadata.yaml missing"
        warnings.warn(text, PartialBagWarning, stacklevel=2)
    ep.update(meta=custom, truncated=bool(status.get("truncated")),
              damaged=list(status.get("damaged", [])), partial=partial,
              missing_steps=missing, missing_messages=lost, path=str(bag_dir))
    return ep


def _episode_topics(metadata: Mapping) -> list[str] | None:
    """The plant-state and learner-status topics of a bag (from metadata.yaml), or None (all)."""
    info = (metadata or {}).get("rosbag2_bagfile_information") or {}
    wanted = tasks.state_types() | {STATUS_TYPE}
    topics = [t["topic_metadata"]["name"] for t in info.get("topics_with_message_count") or []
              if t["topic_metadata"]["type"] in wanted]
    return topics or None


def task_of(type_name: str) -> str:
    """The task whose plant publishes states of ``type_name``."""
    task = tasks.by_state_type(type_name)
    if task is None:
        raise ValueError(f"{type_name!r} is no task's state type "
                         f"({', '.join(sorted(tasks.state_types()))})")
    return task.name


def episode_arrays(states: Mapping[int, object], statuses: Mapping[int, object],
                   with_profiles: bool = True, task: str | None = None) -> dict:
    """Arrays from plant states and learner statuses keyed by step (messages or look-alikes);
    ``task`` (default: from the states' message class) chooses the task's arrays."""
    steps = np.array(sorted(states))
    if task is None:
        cls = type(states[steps[0]])
        task = task_of(f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}")
    ep: dict = {"task": task, "step": steps, "meta": {}}
    ep.update(tasks.get(task).analysis.arrays(states, steps, with_profiles))
    nan = math.nan
    for name in STATUS_FIELDS:
        ep[name] = np.array([float(getattr(statuses[s], name)) if s in statuses else nan for s in steps])
    for name in ("action_applied", "action_sample"):
        ep[name] = np.array([float(getattr(statuses[s], name)[0]) if s in statuses and
                             len(getattr(statuses[s], name)) else nan for s in steps])
    ep["status_count"] = len(statuses)
    return ep


def load_run(run_dir: str | Path, jobs: int = 1, with_profiles: bool = True) -> list[dict]:
    """Every episode_* bag under a run directory, in episode order (``jobs`` processes)."""
    bags = sorted(Path(run_dir).glob("episode_*"))
    if not bags:
        raise FileNotFoundError(f"{run_dir}: no episode_* bags")
    if jobs <= 1:
        return [load_episode(b, with_profiles) for b in bags]
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(load_episode, bags, [with_profiles] * len(bags)))


def block_std(ep: Mapping, block: int = 500) -> np.ndarray:
    """Std of the peak CO in consecutive blocks of ``block`` steps (paper Fig. 5), states 1..T."""
    co = np.asarray(ep["co_peak"])[1:]
    n = len(co) // block
    return co[: n * block].reshape(n, block).std(axis=1)


def aggregate(rows: Iterable[Mapping]) -> dict:
    """Mean and standard deviation across episodes of each metric."""
    rows = list(rows)
    out = {}
    for key in rows[0]:
        vals = np.array([r[key] for r in rows], dtype=float)
        out[key] = float(vals.mean())
        out[key + "_sd"] = float(vals.std(ddof=1)) if len(vals) > 1 else 0.0
    out["episodes"] = len(rows)
    return out


TABLE1_COLUMNS = (("co_mean", "CO mean"), ("co_std", "CO std"), ("co_max", "CO max"),
                  ("co_min", "CO min"), ("energy_kwh", "energy kWh"), ("starts_per_min", "starts/min"),
                  ("over_limit", "> 25 ppm"))


def markdown_table(rows: Mapping[str, Mapping], columns=TABLE1_COLUMNS, spread: bool = True,
                   formats: Mapping[str, tuple] | None = None) -> str:
    """Rows (name -> aggregate) as Markdown; ``formats``: key -> (format, scale)."""
    head = "| case | episodes | " + " | ".join(title for _, title in columns) + " |"
    sep = "|---|---|" + "---|" * len(columns)
    lines = [head, sep]
    for name, agg in rows.items():
        cells = []
        for key, _ in columns:
            fmt, scale = (formats or {}).get(key) or (
                {"energy_kwh": "{:.0f}", "over_limit": "{:.1%}"}.get(key, "{:.2f}"), 1.0)
            cell = fmt.format(agg[key] * scale)
            if spread and agg.get("episodes", 1) > 1 and "%" not in fmt:
                cell += " ± " + fmt.format(agg[key + "_sd"] * scale)
            cells.append(cell)
        lines.append(f"| {name} | {agg.get('episodes', 1)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def csv_table(rows: Mapping[str, Mapping]) -> str:
    buf = io.StringIO()
    keys = sorted({k for agg in rows.values() for k in agg})
    writer = csv.writer(buf)
    writer.writerow(["case", *keys])
    for name, agg in rows.items():
        writer.writerow([name, *[agg.get(k, "") for k in keys]])
    return buf.getvalue()


def summarize_runs(task: str, runs: Mapping[str, list]) -> str:
    """A Markdown summary of finished runs (controller -> bag dirs): the task's table of
    ``analyze`` (its columns, default window and 25 ppm for the tunnel's limit)."""
    analysis = tasks.get(task).analysis
    rows = {}
    for controller, bags in runs.items():
        episodes = [load_episode(b, with_profiles=False) for b in bags]
        for ep in episodes:
            check_whole(ep, allow_partial=False)     # PartialEpisode: no row from a part
        rows[controller] = aggregate(analysis.report(ep, analysis.window, 25.0,
                                                     ep["meta"].get("plant_params", ""))
                                     for ep in episodes)
    columns = [(c[0], c[1]) for c in analysis.columns]
    return markdown_table(rows, columns=columns,
                          formats={c[0]: (c[2], c[3] if len(c) > 3 else 1.0)
                                   for c in analysis.columns})


def excess_metrics(ep: Mapping, window: int = 500, limit_ppm: float = 25.0) -> dict:
    """Beyond Table 1: the time-weighted excess over the last ``window`` steps, the sum over the
    minutes of max(peak CO - limit, 0) [ppm min], and the share of minutes above the limit."""
    co = np.asarray(ep["co_peak"])[-window:]
    return {"excess_ppm_min": float(np.maximum(co - limit_ppm, 0.0).sum()),
            "over_limit": float(np.mean(co > limit_ppm))}


def command_fields() -> dict[str, str]:
    """Each task's command message type -> the field its agent sets (the task table)."""
    return {t.topics.command_type: t.profile.command_field for t in tasks.TASKS.values()}


def commands_by_step(bag_dir: str | Path) -> dict[int, tuple]:
    """The plant commands a bag holds (JetFanCommand fan counts, MotorCommand directions), as
    tuples keyed by the plant step they answer; the first one of a step (an agent answers a
    republished state again, with the same command)."""
    metadata = read_metadata(bag_dir)
    info = metadata.get("rosbag2_bagfile_information") or {}
    fields = command_fields()
    topics = [t["topic_metadata"]["name"] for t in info.get("topics_with_message_count") or []
              if t["topic_metadata"]["type"] in fields]
    out: dict[int, tuple] = {}
    for m in iter_bag(bag_dir, topics=topics or None):
        field = fields.get(m.type)
        if field is None:
            continue
        value = getattr(m.message, field)
        value = tuple(float(v) for v in value) if hasattr(value, "__len__") else (float(value),)
        out.setdefault(int(m.message.step), value)
    return out


def compare_commands(sent: Mapping[int, tuple], replayed: Mapping[int, tuple]) -> dict:
    """Commands sent in a run against those a policy gave for the same states, step by step:
    how many steps each has, which replayed steps are missing, the share of identical commands
    and, per command component, the mean and largest absolute difference and both means."""
    steps = sorted(set(sent) & set(replayed))
    out = {"steps_sent": len(sent), "steps_replayed": len(replayed), "steps_compared": len(steps),
           "missing": sorted(set(sent) - set(replayed))}
    if not steps:
        return out
    a = np.array([sent[s] for s in steps], dtype=float)
    b = np.array([replayed[s] for s in steps], dtype=float)
    diff = np.abs(a - b)
    out.update(identical=float(np.mean(np.all(a == b, axis=1))),
               mean_abs_diff=diff.mean(axis=0).tolist(), max_abs_diff=diff.max(axis=0).tolist(),
               mean_sent=a.mean(axis=0).tolist(), mean_replayed=b.mean(axis=0).tolist())
    return out
