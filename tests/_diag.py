import numpy as np, sys
from trajslam_bench.envs.episode import Episode, EpisodeConfig
from trajslam_bench.envs.runner import choose_target, choose_trajectory_action, agent_seed
from trajslam_bench.agents import make_agent
scen = sys.argv[1]
ep = Episode(EpisodeConfig(scenario=scen))
hi = make_agent("high", "frontier"); lo = make_agent("low", "shortest-path")
stats = []
for seed in [12, 1111, 98, 4321, 123]:
    ep.reset(seed); hi.reset(1)
    while not ep.done:
        info = choose_target(ep, hi)
        if ep.aborted or ep.done: break
        carrot = len(hi.last_path)
        r = ep.run_trajectory(choose_trajectory_action(ep, lo))
        stats.append((info.get("distance", np.nan), info.get("angle_snapped"), info.get("distance_clipped"), info.get("backed_off"), hi.last_target is None, r.target_error, r.steps))
    print(seed, ep.coverage, ep.aborted)
a = np.array(stats, dtype=float)
print("mean dist", np.nanmean(a[:,0]), "snapped", a[:,1].mean(), "clipped", a[:,2].mean(), "backoff", a[:,3].mean(), "random fallback", a[:,4].mean(), "target err", a[:,5].mean(), "steps", a[:,6].mean())
