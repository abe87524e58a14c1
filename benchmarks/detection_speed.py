#!/usr/bin/env python3
"""Every object of each BCCD val photo (`localize --all` on a grid model), two binaries in
turn on each photo, every photo twice: the median, 90th percentile and largest search time
(`elapsed_ms`: pyramid, blocks, network, NMS) and the mean CPU time of the whole process
(user + system, start and model loading included).

    python3 benchmarks/detection_speed.py OLD_BIN NEW_BIN MODEL_DIR BCCD_DIR OUT.json

MODEL_DIR is the model folder of `bidirnet detector --config experiments/bccd.toml`.
Run it with nothing else on the machine: the times are wall-clock."""
import json, os, resource, statistics as st, subprocess, sys, tempfile, time
old, new, model, root, out = sys.argv[1:6]
tmp = tempfile.mkdtemp()
names = [l.strip() for l in open(f"{root}/ImageSets/Main/val.txt") if l.strip()]
res = {"old": {"ms": [], "cpu_ms": []}, "new": {"ms": [], "cpu_ms": []}}
load0 = open("/proc/loadavg").read().split()[:3]
for rep in range(2):
    for n in names:
        for tag, b in (("old", old), ("new", new)):
            cmd = [b, "localize", "--quiet", "--model", model, "--image", f"{root}/JPEGImages/{n}.jpg",
                   "--all", "--threshold", "0.05", "--grid-stride", "0.25", "--nms-iou", "0.4",
                   "--threads", "2", "--json", os.path.join(tmp, f"{tag}.json")]
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            res[tag]["ms"].append(json.load(open(os.path.join(tmp, f"{tag}.json")))["elapsed_ms"])
            res[tag]["cpu_ms"].append(1e3 * (r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime))
load1 = open("/proc/loadavg").read().split()[:3]
cpu = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
summary = {tag: {"median_ms": st.median(v["ms"]), "p90_ms": sorted(v["ms"])[int(0.9 * len(v["ms"]))],
                 "max_ms": max(v["ms"]), "mean_cpu_ms": st.mean(v["cpu_ms"]), "runs": len(v["ms"])}
           for tag, v in res.items()}
report = {"what": f"localize --all on each BCCD val photo ({len(names)}, twice), model {model}, --threads 2",
          "cpu": cpu, "cores": os.cpu_count(), "load_average_start": load0, "load_average_end": load1,
          "date": time.strftime("%Y-%m-%d"), "old": summary["old"], "new": summary["new"],
          "speedup_median": summary["old"]["median_ms"] / summary["new"]["median_ms"]}
json.dump(report, open(out, "w"), indent=2)
print(json.dumps(report, indent=2))
