"""decswarm's cold NBO solve against IPOPT (CasADi, exact AD derivatives) and SLSQP (scipy,
CasADi's exact gradient) on the criterion bench's random instances (issue 15).

    pip install casadi==3.8.2 scipy numpy
    DECSWARM_BENCH_INSTANCES=/tmp/nbo cargo bench -p decswarm-core --bench core -- nomatch
    cargo build --release
    python3 docs/bench/ipopt_slsqp.py /tmp/nbo/pair.json /tmp/nbo/nine.json

IPOPT's and SLSQP's results are kept next to each instance file (`pair.json.ref.json`): a
second call compares decswarm against them without solving them again (delete the file to
solve them again).

Every solver minimises the same smoothed surrogate (decswarm's: the goal distance with
ε = 1 mm, the collision term faded out by a smoothstep over [d_coll, d_coll + 1 m]) under
the same box, from five starts each: zero controls, and four random ones from a fixed seed.
decswarm makes the cold solve its agents make (`decswarm solve`: two starts, and a mirrored one
per UAV that comes near another in a pair). Each answer
is then scored on the thesis's exact J, computed here; the script first checks that this
exact J, at decswarm's controls, equals the cost decswarm reports. Times: decswarm's
`solve_us` (both starts), IPOPT's and SLSQP's wall time of one start (median over starts),
all on this machine.
"""
import json, math, os, statistics, subprocess, sys, time

import casadi as ca
import numpy as np
from scipy.optimize import minimize

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.join(ROOT, 'target/release/decswarm')
K = dict(dt=0.5, g=9.81, v_min=0.0, v_max=20.0, v_turn_min=1.0, f_max=5.0, phi_max=math.pi / 4)
H, W1, W2, D_COLL, WIDTH, EPS = 7, 1.0, 100.0, 10.0, 1.0, 1e-3


def rollout(uavs, u, m, lib):
    """UAV m's positions after each of the H controls (explicit Euler, as decswarm's)."""
    s = uavs[m]
    x, y, v, th = s['x'], s['y'], s['v'], s['heading']
    out = []
    for k in range(H):
        f, phi = u[(m * H + k) * 2], u[(m * H + k) * 2 + 1]
        nx, ny = x + v * K['dt'] * lib.cos(th), y + v * K['dt'] * lib.sin(th)
        nv = lib.fmin(lib.fmax(v + f * K['dt'], K['v_min']), K['v_max'])
        nth = th + K['g'] * K['dt'] * lib.tan(phi) / lib.fmax(v, K['v_turn_min'])
        x, y, v, th = nx, ny, nv, nth
        out.append((x, y))
    return out


def cost(uavs, u, lib, smooth):
    """With `smooth`, decswarm's surrogate (CostEval::Smooth) as a CasADi expression (lib =
    ca); else the thesis's exact J, Σ_k w1·Σ‖pos − goal‖ + w2·Σ (1/d)·𝟙(d < d_coll) (lib = np)."""
    pos = [rollout(uavs, u, m, lib) for m in range(len(uavs))]
    eps2 = EPS ** 2 if smooth else 0.0
    j = 0.0
    for k in range(H):
        for m, s in enumerate(uavs):
            j += W1 * lib.sqrt((pos[m][k][0] - s['goal'][0]) ** 2 + (pos[m][k][1] - s['goal'][1]) ** 2 + eps2)
        for a in range(len(uavs)):
            for b in range(a + 1, len(uavs)):
                d = lib.sqrt((pos[a][k][0] - pos[b][k][0]) ** 2 + (pos[a][k][1] - pos[b][k][1]) ** 2 + 1e-12 * smooth)
                if smooth:
                    t = ca.fmin(ca.fmax((d - D_COLL) / WIDTH, 0), 1)
                    j += W2 * (1 - t * t * (3 - 2 * t)) / ca.fmax(d, 1e-3)
                elif d < D_COLL:
                    j += W2 / max(d, 1e-3)
    return j


def surrogate(uavs, u):
    return cost(uavs, u, ca, True)


def exact(uavs, u):
    return float(cost(uavs, u, np, False))


def starts(n, rng):
    lo = np.array([-K['f_max'] if i % 2 == 0 else -K['phi_max'] for i in range(n)])
    return [np.zeros(n)] + [rng.uniform(lo, -lo) for _ in range(4)]


def main(files):
    rng = np.random.default_rng(15)
    for path in files:
        insts = json.load(open(path))
        ours = [json.loads(l) for l in subprocess.run([BIN, 'solve', '--input', path], capture_output=True,
                                                       text=True, check=True).stdout.splitlines()]
        ref_path = path + '.ref.json'
        refs = json.load(open(ref_path)) if os.path.exists(ref_path) else None
        if refs is not None and len(refs) != len(insts):
            sys.exit(f"{ref_path} holds {len(refs)} results for {len(insts)} instances: delete it")
        new_refs = []
        rows = []
        for i, (inst, mine) in enumerate(zip(insts, ours)):
            uavs = inst['uavs']
            n = 2 * H * len(uavs)
            u_mine = [c for uav in mine['controls'] for step in uav for c in step]
            check = exact(uavs, u_mine)
            assert abs(check - mine['cost']) <= 1e-6 * abs(check), (check, mine['cost'])
            if refs is not None:
                r = refs[i]
                rows.append((mine['cost'], r['ipopt'], r['slsqp'], mine['solve_us'] / 1e3, r['ipopt_ms'], r['slsqp_ms']))
                print(f"  J decswarm {rows[-1][0]:.4f}  IPOPT {r['ipopt']:.4f}  SLSQP {r['slsqp']:.4f} (kept)", flush=True)
                continue
            x = ca.SX.sym('u', n)
            jx = surrogate(uavs, x)
            lo = [-K['f_max'] if i % 2 == 0 else -K['phi_max'] for i in range(n)]
            hi = [-v for v in lo]
            ip = ca.nlpsol('ip', 'ipopt', {'x': x, 'f': jx},
                           {'ipopt.print_level': 0, 'print_time': 0, 'ipopt.tol': 1e-8, 'ipopt.max_iter': 3000})
            fg = ca.Function('fg', [x], [jx, ca.gradient(jx, x)])
            best_ip, best_sq, t_ip, t_sq = math.inf, math.inf, [], []
            for x0 in starts(n, rng):
                t0 = time.perf_counter()
                r = ip(x0=x0, lbx=lo, ubx=hi)
                t_ip.append(time.perf_counter() - t0)
                best_ip = min(best_ip, exact(uavs, np.array(r['x']).ravel()))
                t0 = time.perf_counter()
                r = minimize(lambda v: float(fg(v)[0]), x0, jac=lambda v: np.array(fg(v)[1]).ravel(), method='SLSQP',
                             bounds=list(zip(lo, hi)), options={'maxiter': 3000, 'ftol': 1e-12})
                t_sq.append(time.perf_counter() - t0)
                best_sq = min(best_sq, exact(uavs, r.x))
            rows.append((mine['cost'], best_ip, best_sq, mine['solve_us'] / 1e3, statistics.median(t_ip) * 1e3,
                         statistics.median(t_sq) * 1e3))
            new_refs.append({'ipopt': best_ip, 'slsqp': best_sq, 'ipopt_ms': rows[-1][4], 'slsqp_ms': rows[-1][5]})
            print(f"  J decswarm {rows[-1][0]:.4f}  IPOPT {best_ip:.4f}  SLSQP {best_sq:.4f}", flush=True)
        if refs is None:
            json.dump(new_refs, open(ref_path, 'w'))
        ref = [min(r[1], r[2]) for r in rows]
        above = [i for i, (r, b) in enumerate(zip(rows, ref)) if r[0] > b * (1 + 1e-6)]
        worse = len(above)
        worst = max((r[0] - b) / b for r, b in zip(rows, ref))
        summed = (sum(r[0] for r in rows) - sum(ref)) / sum(ref)
        med = lambda i: statistics.median(r[i] for r in rows)
        print(f"{os.path.basename(path)} ({len(rows)} instances): median ms: decswarm {med(3):.3f} (cold solve, "
              f"every start), IPOPT {med(4):.1f}, SLSQP {med(5):.1f} (one start each)")
        print(f"  decswarm's J above the better of IPOPT's and SLSQP's best of 5 starts by > 1e-6: {worse} of "
              f"{len(rows)} {above}; worst {worst:+.2e}; summed {summed:+.2e}")


if __name__ == '__main__':
    main(sys.argv[1:])
