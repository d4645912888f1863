"""kac_tools.runs.trials: the experiment scripts' trial cache finds a stored trial only under its
key, reads the files the scripts have always written, and never leaves half a file."""
import json

from kac_tools.experiments import crawler_trials as ct
from kac_tools.runs.trials import TrialCache, TrialLog, digest, read_json, slug


def test_a_trial_is_found_under_its_key_only(tmp_path):
    cache = TrialCache(tmp_path / "trials", field="metrics", indent=1)
    key = {"case": "pi", "seed": 1, "steps": 300}
    assert cache.get("pi_seed1.json", key) is None              # not run yet
    path = cache.put("pi_seed1.json", key, {"co_std": 0.5})
    assert path == tmp_path / "trials" / "pi_seed1.json"
    assert cache.get("pi_seed1.json", key) == {"co_std": 0.5}
    assert cache.get("pi_seed1.json", {**key, "steps": 600}) is None   # a changed setting
    assert [p.name for p in (tmp_path / "trials").iterdir()] == ["pi_seed1.json"]   # no .tmp


def test_the_compare_sb3_and_benchmark_files_as_written_before_are_read(tmp_path):
    key = {"case": "SB3 PPO (defaults)", "spec": ["sb3", "ppo", {}], "seed": 1,
           "mode": "smooth", "steps": 300}
    (tmp_path / "a.json").write_text(json.dumps({"key": key, "metrics": {"co_max": 26.0}},
                                                indent=1))
    assert TrialCache(tmp_path, field="metrics").get("a.json", key) == {"co_max": 26.0}
    (tmp_path / "b.json").write_text(json.dumps({"key": key, "result": [1, 2]}))
    assert TrialCache(tmp_path, field="result").get("b.json", key) == [1, 2]


def test_an_unreadable_file_is_a_trial_not_run(tmp_path):
    (tmp_path / "x.json").write_text('{"key": {"seed": 1}, "res')    # a stopped writer's half
    assert read_json(tmp_path / "x.json") is None
    assert TrialCache(tmp_path).get("x.json", {"seed": 1}) is None


def test_a_crawler_record_is_its_own_file_and_carries_its_key(tmp_path):
    values = {"critic.window": 15, "critic.gamma": 0.95}
    rec = {"method": "main", "window": 15, "seed": 3, "steps": 300,
           "params_hash": ct.params_hash(values), "fraction_last": 0.25}
    # the layout experiment_crawler.py has always written: OUT/trials/<backend>/<setting>/seed_NNNN.json
    old = tmp_path / "trials" / "inprocess" / "main_N15" / "seed_0003.json"
    old.parent.mkdir(parents=True)
    old.write_text(json.dumps(rec))
    job = ct.Planned("main", 15, 3, values)
    store = ct.cache(tmp_path, "inprocess")
    assert ct.load(store, job, 300) == rec
    assert ct.load(store, job, 600) is None                               # other steps
    assert ct.load(store, ct.Planned("main", 15, 3, {**values, "critic.gamma": 0.9}), 300) is None
    ct.save(store, {**rec, "seed": 4})
    assert json.loads(old.with_name("seed_0004.json").read_text())["seed"] == 4
    # the hash is the one the stored summaries were made with: sha1 of sorted-key JSON, 10 digits
    import hashlib
    assert ct.params_hash(values) == hashlib.sha1(
        json.dumps(values, sort_keys=True).encode()).hexdigest()[:10]


def test_the_tuning_log_appends_and_a_later_row_wins(tmp_path):
    path = tmp_path / "tuning" / "results.jsonl"
    log = TrialLog(path)
    log.add({"key": "k1", "name": "pi", "metrics": {"co_std": 1.0}})
    log.add({"key": "k2", "name": "dqn", "metrics": {"co_std": 2.0}})
    log.add({"key": "k1", "name": "pi", "metrics": {"co_std": 0.5}})
    again = TrialLog(path)
    assert again.get("k1") == {"co_std": 0.5} and again.get("k2") == {"co_std": 2.0}
    assert again.get("k3") is None
    assert len(path.read_text().splitlines()) == 3


def test_names_and_digests():
    assert slug("SB3 PPO (tuned)") == "SB3_PPO__tuned_"
    assert digest({"b": 1, "a": 2}) == digest({"a": 2, "b": 1}) and len(digest({})) == 10
