"""The sitting driver's parsing and ratio logic, on lines in the benches' and peers' formats.
Standard library only (no torch): `python3 -m unittest peers/test_sitting.py`."""
import json
import sys
import unittest
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import sitting  # noqa: E402

# One line of each bench, as gene-host/benches/*.rs print them (values made up).
BENCH = {
    "refit": """\
{"case":"refit_2d_k1_reference","states":10000,"state_dim":2,"k":1,"candidates":10000,"T":200,"batch":256,"kl_weight":1,"total_ms":130.0,"train_ms":99.0,"encode_ms":1.00,"kde_ms":2.00,"score_ms":3.00,"sample_decode_ms":0.50,"recon_mse":0.0100,"spread_bandwidths":9.0,"pytorch_scipy_ms":936,"speedup":7.2}
{"case":"refit_37d_k5_reference","states":20000,"state_dim":37,"k":5,"candidates":10000,"T":200,"batch":256,"kl_weight":1,"total_ms":400.0,"train_ms":99.0,"encode_ms":1.00,"kde_ms":2.00,"score_ms":3.00,"sample_decode_ms":0.50,"recon_mse":0.0100,"spread_bandwidths":3.5,"pytorch_scipy_ms":2594,"speedup":6.5}
""",
    "rl": """\
{"case":"ppo_update","threads":2,"transitions":200,"epochs":10,"minibatch":64,"hidden":[128,128],"obs_dim":2,"act_dim":2,"repeats":11,"median_ms":40.000,"min_ms":38.000,"median_thread_cpu_ms":30.000,"pytorch_ms":79,"speedup_vs_pytorch":1.98,"speedup_vs_pytorch_cpu_time":2.63}
{"case":"ppo_update_one_thread","threads":1,"transitions":200,"epochs":10,"minibatch":64,"hidden":[128,128],"obs_dim":2,"act_dim":2,"repeats":11,"median_ms":50.000,"min_ms":48.000,"median_thread_cpu_ms":49.000,"pytorch_ms":79,"speedup_vs_pytorch":1.58,"speedup_vs_pytorch_cpu_time":1.61}
""",
    "maddpg": """\
{"case":"maddpg_update","agents":3,"batch":1024,"hidden":[64,64],"obs_dim":14,"threads":1,"updates":100,"ms":21.000,"median_ms":20.000,"blocks":5,"cpu_ms":20.100,"peer":"pytorch cpu","peer_ms":12,"speedup":0.60}
{"case":"maddpg_update","agents":3,"batch":1024,"hidden":[64,64],"obs_dim":14,"threads":2,"updates":120,"ms":26.000,"median_ms":25.000,"blocks":6,"cpu_ms":null,"peer":"pytorch cpu","peer_ms":12,"speedup":0.48}
""",
    "envs": """\
{"env":"maze","steps_per_s":7000000,"peer":"numpy point maze","peer_steps_per_s":70000,"ratio":100.0}
{"env":"coop_nav_n3","steps_per_s":400000,"peer":"PettingZoo MPE simple_spread N=3","peer_steps_per_s":3748,"ratio":106.7}
{"env":"maze_ant","steps_per_s":2000,"peer":"Gymnasium MuJoCo Ant-v5 (one core)","peer_steps_per_s":3950,"ratio":0.5,"threads":1,"control_period_s":0.100,"sim_s_per_s":200.0,"peer_sim_s_per_s":197.5,"sim_ratio":1.01}
{"env":"maze_ant","steps_per_s":3900,"peer":"Gymnasium MuJoCo Ant-v5 (one core)","peer_steps_per_s":3950,"ratio":1.0,"threads":2,"control_period_s":0.100,"sim_s_per_s":390.0,"peer_sim_s_per_s":197.5,"sim_ratio":1.97}
""",
}

PEERS = {
    "peer_generator.py": {"script": "peer_generator", "cases": [
        {"state_dim": 2, "k": 1, "torch_threads": 1, "median_ms": {"total_scipy": 1300.0}},
        {"state_dim": 2, "k": 1, "torch_threads": 2, "median_ms": {"total_scipy": 900.0}},
        {"state_dim": 37, "k": 5, "torch_threads": 1, "median_ms": {"total_scipy": 8000.0}},
    ]},
    "peer_ppo.py": {"script": "peer_ppo", "results": [
        {"torch_threads": 1, "ppo_mb64": {"ms_per_update": 500.0},
         "maddpg_3ag_b1024": {"ms_per_update": 70.0}},
        {"torch_threads": 2, "ppo_mb64": {"ms_per_update": 300.0},
         "maddpg_3ag_b1024": {"ms_per_update": 50.0}},
    ]},
    "peer_envs.py": {"script": "peer_envs", "point_maze_steps_per_s": 70000.0,
                     "simple_spread_N3_steps_per_s": 4000.0, "ant_env_steps_per_s": 4000.0,
                     "ant_frame_skip": 5, "ant_timestep": 0.01},
}


def records():
    return {g: sitting.json_lines("cargo noise\n" + text) for g, text in BENCH.items()}


class Parsing(unittest.TestCase):
    def test_json_lines_skips_other_output(self):
        self.assertEqual(sitting.json_lines('warning: x\n{"a":1}\n{broken\n[1]\n {"b":2}\n'),
                         [{"a": 1}, {"b": 2}])

    def test_each_case_reads_its_own_line_and_the_one_thread_peer(self):
        values, errors = sitting.round_values(records(), PEERS, list(sitting.GROUPS))
        # The fixtures lack two of our lines and one peer figure: each is named.
        self.assertEqual(len(errors), 4, errors)
        self.assertIn("refit 2-D k=1, our defaults: the refit bench printed no such", errors[0])
        self.assertEqual(values["refit 2-D k=1, reference settings"], (130.0, 1300.0))
        self.assertEqual(values["refit 37-D k=5, reference settings"], (400.0, 8000.0))
        self.assertEqual(values["PPO update, 2 threads"], (40.0, 500.0))
        self.assertEqual(values["PPO update, 1 thread"], (50.0, 500.0))
        self.assertEqual(values["MADDPG update, 1 thread"], (20.0, 70.0))
        self.assertEqual(values["MADDPG update, 2 threads"], (25.0, 70.0))
        # The same update by our mean over the whole time, the figure of earlier sittings.
        self.assertEqual(values["MADDPG update, 1 thread, our mean"], (21.0, 70.0))
        self.assertEqual(values["Coop Nav N=3 vs PettingZoo MPE"], (400000.0, 4000.0))
        self.assertEqual(values["Maze Ant vs MuJoCo Ant, env steps"], (2000.0, 4000.0))
        ours, peer = values["Maze Ant vs MuJoCo Ant, simulated s"]
        self.assertEqual(ours, 200.0)
        self.assertAlmostEqual(peer, 200.0)
        # Missing lines or fields are None.
        self.assertEqual(values["refit 2-D k=1, our defaults"], (None, 1300.0))
        self.assertEqual(values["Coop Nav N=4 vs PettingZoo MPE"], (None, None))

    def test_a_peer_without_ant_is_no_error(self):
        peers = json.loads(json.dumps(PEERS))
        del peers["peer_envs.py"]["ant_env_steps_per_s"]
        recs = records()
        recs["envs"] += [{"env": "coop_nav_n4", "steps_per_s": 3e5}]
        peers["peer_envs.py"]["simple_spread_N4_steps_per_s"] = 3000.0
        values, errors = sitting.round_values(recs, peers, ["envs"])
        self.assertEqual(errors, [])
        self.assertEqual(values["Maze Ant vs MuJoCo Ant, env steps"], (2000.0, None))
        self.assertEqual(values["Maze Ant vs MuJoCo Ant, simulated s"], (200.0, None))

    def test_only_selected_groups(self):
        values, _ = sitting.round_values(records(), PEERS, ["maddpg"])
        self.assertEqual(sorted(values), ["MADDPG update, 1 thread", "MADDPG update, 1 thread, our mean",
                                          "MADDPG update, 2 threads"])

    def test_a_peer_without_a_one_thread_entry_is_an_error(self):
        peers = json.loads(json.dumps(PEERS))
        for r in peers["peer_ppo.py"]["results"]:
            r["torch_threads"] = 2
        values, errors = sitting.round_values(records(), peers, ["maddpg"])
        self.assertEqual(values["MADDPG update, 1 thread"], (20.0, None))
        self.assertEqual(len(errors), 3)
        self.assertIn("torch_threads == 1", errors[0])


class Ratios(unittest.TestCase):
    def test_times_speedup_is_peer_over_ours_per_round(self):
        s = sitting.summarize("ms", [(10.0, 100.0), (20.0, 100.0), (12.0, 60.0), (None, 50.0)])
        self.assertEqual(s["speedup_per_round"], [10.0, 5.0, 5.0])
        self.assertEqual((s["speedup_min"], s["speedup_median"], s["speedup_max"]),
                         (5.0, 5.0, 10.0))
        self.assertEqual((s["ours_best"], s["ours_median"]), (10.0, 12.0))
        self.assertEqual((s["peer_best"], s["peer_median"]), (50.0, 80.0))

    def test_rates_speedup_is_ours_over_peer_and_best_is_max(self):
        s = sitting.summarize("steps/s", [(300.0, 100.0), (100.0, 100.0)])
        self.assertEqual(s["speedup_per_round"], [3.0, 1.0])
        self.assertEqual((s["ours_best"], s["peer_best"]), (300.0, 100.0))

    def test_no_complete_round_gives_no_ratio(self):
        s = sitting.summarize("ms", [(None, 5.0)])
        self.assertIsNone(s["speedup_median"])
        self.assertIn("-", sitting.table([("x", "ms", s)]))


if __name__ == "__main__":
    unittest.main()
