"""Candidates for the self-setting learner's start, measured against the suite record
(``bench/results/peers_suite.json``): each candidate's untuned run (20 evaluation seeds, the
suite's programs) over the best tuned pi2jax variant of the record, per task and budget::

    python bench/self_setting_candidates.py viapoint_moved,via3d,reach_disc base:pibb:0.1:none

A candidate is ``name:weighting:reach:levels[:rate[:damping[:pi2_updates[:g]]]]``: ``reach``
the DMP-scale fraction (0.1: the default start), ``levels`` ``lo-hi`` (the first update's
trials spread geometrically over ``lo..hi`` times the start, step size restarted at the
favoured level) or ``none``, ``rate`` covariance_rate, ``damping`` a factor on CSA's
d_sigma, ``pi2_updates`` updates with PI² weighting before PI^BB, ``g`` the favoured level as
a weighted geometric mean. ``tuned_self`` is the candidate's own tuned run (sigma_0 grid) over
the record's best tuned pi2jax variant.
"""
import sys, json, dataclasses, time, functools
sys.path.insert(0, __import__('os').path.dirname(__file__))
import numpy as np
import peers
from pi2jax import config as config_lib, exploration
rec = json.load(open(__import__('os').path.join(__import__('os').path.dirname(__file__), 'results', 'peers_suite.json')))
tasks = sys.argv[1].split(',')
variants = sys.argv[2:]  # name:weighting:reach:startlo-hi|none[:rate]
peers._register_suite_tasks()
at=[10,30,100]; sig=[5.,20.,80.,320.]
seeds, tune = np.arange(20), 10_000+np.arange(10)
orig = exploration.dmp_noise
for t in tasks:
    exp = config_lib.build(config_lib.load('configs/viapoint.yaml', peers.SUITE[t][1]))
    ms = rec['tasks'][t]['methods']
    pi2jax_labels=[l for l in ms if not (l.startswith('pycma') or l.startswith('evosax'))]
    bestours = {u: min(ms[l]['tuned'][str(u)]['mean'] for l in pi2jax_labels) for u in at}
    bestpeer = {u: min(ms[l]['tuned'][str(u)]['mean'] for l in ms if l not in pi2jax_labels) for u in at}
    for v in variants:
        f = v.split(':')
        name, wt, reach, st = f[:4]
        exploration.CSA_DAMPING = float(f[5]) if len(f) > 5 else 1.0
        exploration.PI2_FIRST = int(f[6]) if len(f) > 6 else 0
        exploration.START_GEOMETRIC = len(f) > 7 and f[7] == "g"
        rate = float(f[4]) if len(f) > 4 else 0.3
        exploration.START_LEVELS = None if st=='none' else tuple(map(float, st.split('-')))
        exploration.dmp_noise = functools.partial(orig, reach=float(reach))
        peers._PROGRAMS.clear()
        peers.SUITE_PI2JAX['x'] = ('x', dict(weighting=wt, covariance='csa', covariance_rate=rate))
        peers.SELF_SETTING = ('x',)
        t0=time.time()
        r = peers.suite_sessions('x', exp, sig, tune, seeds, 100)
        c = r['untuned']
        m = {u: peers._finite_mean(c[:, u-1]) for u in at}
        tun = {}
        for u in at:
            tt = peers._finite_mean(r['grid_tune'][:, :, u-1], axis=1); b = int(np.argmin(tt))
            tun[u] = peers._finite_mean(r['grid_eval'][b, :, u-1])
        print(f"| {t} | {name} | {r['untuned_sigma']:.3g} | " + " | ".join(f"{m[u]:.4g} ({m[u]/bestours[u]:.2f})" for u in at)
              + " | " + " | ".join(f"{m[u]/bestpeer[u]:.2f}" for u in at)
              + " | " + " ".join(f"{tun[u]/bestours[u]:.2f}" for u in at) + " |", flush=True)
