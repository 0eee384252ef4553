"""SortShape-v2: how far off each shape may be dropped over its hole, and which holes it goes through.

    .venv/bin/python docs/results/sort_shape_v2/hole_tolerances.py   # 4 min; output: hole_tolerances.txt

Each count is of drops from 2 mm over the lid (``placement_checks.drop_shape_in_hole``) that end
with the shape inside the sorter: turned (5 seeds), moved along the lid's x and y (5 seeds), and
over every hole at 12 yaws, every 30 deg (seed 0).
"""
from ms_graspcorrect.envs import make_env
from ms_graspcorrect.tasks.placement_checks import drop_shape_in_hole
from ms_graspcorrect.tasks.sort_shape_v2 import SHAPES
env = make_env('SortShape-v2'); names = list(SHAPES)
def through(shape, hole=None, seeds=range(5), **kw):
    n = 0
    for s in seeds:
        env.reset(seed=s, options=dict(variation=names[shape]))
        n += bool(drop_shape_in_hole(env, shape, hole, **kw)['is_placed'][0])
    return n
print('turn', [0, 5, 10, 15, 20, 25, 30])
for k, name in enumerate(names):
    print(name, [through(k, turn_deg=t) for t in (0, 5, 10, 15, 20, 25, 30)])
print('offset mm', [0, 2, 3, 4, 5])
for k, name in enumerate(names):
    print(name, [through(k, offset=(d / 1000, 0.0)) for d in (0, 2, 3, 4, 5)], [through(k, offset=(0.0, d / 1000)) for d in (0, 2, 3, 4, 5)])
print('shape \\ hole (yaws of 12 tried, every 30 deg, that pass)', names)
for k, name in enumerate(names):
    print(name, [sum(through(k, h, seeds=[0], turn_deg=a) for a in range(0, 360, 30)) for h in range(5)])
