"""The centralized solver's objective gap: what its iteration budget leaves on the table.

    cargo build --release
    python3 docs/bench/objective_gap.py RUN_DIR [RUN_DIR ...] [--every 4] [--budgets 200,20000]

RUN_DIR is a centralized formation run (`control = "centralized"`), for instance one of
the `tc-vs-n` study's under `results/thesis/tc-vs-n/runs/`. At every `--every`-th tick the
script takes the UAVs' states and goals from `ticks.csv`, builds the one joint NBO problem
the central planner solved at that tick (every UAV, the run's kinematics and weights from
its `scenario.toml`), and solves it with `decswarm solve` under each budget. It prints, per
tick, each budget's cost J, iterations and status, and the gap (J_small − J_big) / J_big.

The in-run solve starts warm from the previous tick's shifted plan; `decswarm solve` starts
cold (the agents' cold solve: two starts, and a mirrored one per close pair). So this is
the gap of a cold solve under each budget, not of the run's own decisions.
"""
import csv, json, os, statistics, subprocess, sys, tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.join(ROOT, 'target/release/decswarm')


def instances(run, every):
    sc = tomllib.load(open(os.path.join(run, 'scenario.toml'), 'rb'))
    if sc.get('control') != 'centralized' or sc.get('mission', 'formation') != 'formation':
        sys.exit(f'{run}: not a centralized formation run')
    k, nbo = sc['uav']['kinematics'], sc['nbo']
    params = {key: k[key] for key in ('dt', 'g', 'v_min', 'v_max', 'v_turn_min', 'f_max', 'phi_max') if key in k}
    params.update({key: nbo[key] for key in ('horizon', 'w1', 'w2', 'd_coll', 'tolerance') if key in nbo})
    by_tick = {}
    with open(os.path.join(run, 'ticks.csv')) as f:
        for r in csv.DictReader(f):
            if r['agent'].startswith('uav-'):
                by_tick.setdefault(int(r['tick']), []).append(r)
    out = []
    for tick in sorted(by_tick):
        if tick % every:
            continue
        rows = sorted(by_tick[tick], key=lambda r: int(r['agent'][4:]))
        uavs = [{'x': float(r['x']), 'y': float(r['y']), 'v': float(r['v']), 'heading': float(r['heading']),
                 'goal': [float(r['goal_x']), float(r['goal_y'])]} for r in rows]
        out.append((tick, {'problem': 'formation', 'params': params, 'uavs': uavs}))
    return out


def solve(insts, budget):
    body = [dict(i, params=dict(i['params'], max_iterations=budget)) for _, i in insts]
    res = subprocess.run([BIN, 'solve', '--input', '-'], input=json.dumps(body), capture_output=True, text=True,
                         check=True)
    return [json.loads(l) for l in res.stdout.splitlines()]


def main():
    args, every, budgets = [], 4, (200, 20000)
    it = iter(sys.argv[1:])
    for a in it:
        if a == '--every':
            every = int(next(it))
        elif a == '--budgets':
            budgets = tuple(int(b) for b in next(it).split(','))
        else:
            args.append(a)
    if not args or len(budgets) != 2:
        sys.exit(__doc__)
    small, big = budgets
    for run in args:
        insts = instances(run, every)
        a, b = solve(insts, small), solve(insts, big)
        gaps = []
        print(f'{run}: {len(insts[0][1]["uavs"])} UAVs, budgets {small} and {big}')
        print('tick  J_small  iters status  J_big  iters status  gap')
        for (tick, _), x, y in zip(insts, a, b):
            gap = (x['cost'] - y['cost']) / abs(y['cost'])
            gaps.append(gap)
            print(f"{tick:4d} {x['cost']:10.2f} {x['iterations']:5d} {x['status']:>14s} "
                  f"{y['cost']:10.2f} {y['iterations']:5d} {y['status']:>14s} {100 * gap:7.3f} %")
        print(f'median gap {100 * statistics.median(gaps):.3f} %, largest {100 * max(gaps):.3f} %\n')


if __name__ == '__main__':
    main()
