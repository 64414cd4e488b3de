"""Peak memory and load time of a large city model (default 10 km x 10 km).

Generates a grid city (:mod:`stereoloc_gym.world.cityjson_grid`: LoD1 buildings along
every block edge, a Road surface along every street) as a CityJSON file, then, in a
fresh process, reads it (:func:`~stereoloc_gym.world.cityjson.load_cityjson`), builds
its world (:func:`~stereoloc_gym.world.city_model.city_world`: textures, the route
derived from the roads) and draws a 60 s route over it (ground heights and sky openness
along it), and prints the wall and CPU times of each step and that process's peak
resident memory (``ru_maxrss``).

    .venv/bin/python scripts/city_memory.py            # 10 km x 10 km
    .venv/bin/python scripts/city_memory.py --extent-m 2000
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import sys
import tempfile
import time
from pathlib import Path


def _measure(path: str, out: mp.Queue) -> None:  # type: ignore[type-arg]
    import warnings

    import numpy as np

    from stereoloc_gym.config.schema import RouteConfig
    from stereoloc_gym.world.city_model import city_world
    from stereoloc_gym.world.cityjson import load_cityjson
    from stereoloc_gym.world.route import generate_route, route_length_m

    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = load_cityjson(path)
    t1, c1 = time.perf_counter(), time.process_time()
    world = city_world(model, seed=0)
    t2, c2 = time.perf_counter(), time.process_time()
    traj = generate_route(world, RouteConfig(), 10.0, 600, np.random.default_rng(0))
    xy = traj.world_T_vehicle[:, :2, 3]
    world.sky_openness(xy)
    t3, c3 = time.perf_counter(), time.process_time()
    out.put(
        {
            "objects": len(model.objects),
            "triangles": int(sum(len(o.triangles) for o in model.objects)),
            "extent_m": np.ptp(model.bounds()[:, :2], axis=0).round(1).tolist(),
            "load_s": round(t1 - t0, 1),
            "world_s": round(t2 - t1, 1),
            "route_s": round(t3 - t2, 1),
            "load_cpu_s": round(c1 - c0, 1),
            "world_cpu_s": round(c2 - c1, 1),
            "route_cpu_s": round(c3 - c2, 1),
            "route_m": round(route_length_m(traj), 1),
            "route_window_xy": world.metadata.get("route_window_xy"),
            "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
            "rss_after_imports_mib": round(base),
        }
    )


def main(argv: list[str] | None = None) -> int:
    """Generate, load and measure; prints one JSON line."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--extent-m", type=float, default=10_000.0, help="side of the city, m")
    p.add_argument("--keep", type=Path, help="write the model here (and keep it)")
    a = p.parse_args(argv)

    import numpy as np

    from stereoloc_gym.world.cityjson_grid import GridCity, grid_city_document

    g = GridCity(extent_m=a.extent_m, block_m=100.0, width_m=(20.0, 60.0), gap_m=(2.0, 10.0))
    with tempfile.TemporaryDirectory() as tmp:
        path = a.keep or Path(tmp) / "grid.city.json"
        t0 = time.perf_counter()
        path.write_text(json.dumps(grid_city_document(g, np.random.default_rng(0))))
        gen_s = time.perf_counter() - t0
        ctx = mp.get_context("spawn")
        q = ctx.Queue()
        proc = ctx.Process(target=_measure, args=(str(path), q))
        proc.start()
        res = q.get()
        proc.join()
        res["file_mib"] = round(path.stat().st_size / 2**20, 1)
        res["generate_s"] = round(gen_s, 1)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
