#!/usr/bin/env python3
"""Every object of each BCCD val photo (`localize --all` on a grid model), two binaries in
turn on each photo, every photo twice: the median, 90th percentile and largest search time
(`elapsed_ms`: pyramid, blocks, network, NMS) and the mean CPU time of the whole process
(user + system, start and model loading included).

    python3 benchmarks/detection_speed.py OLD_BIN NEW_BIN MODEL_DIR BCCD_DIR OUT.json \
        [--old-model DIR] [--old-flags "..."] [--new-flags "..."]

MODEL_DIR is the model folder of `bidirnet detector --config experiments/bccd.toml`; the old
binary searches --old-model when given (another model, e.g. the gray one before colour). Each
binary gets `--threshold 0.05 --grid-stride 0.25` and its flags (default `--nms-iou 0.4`; for
the current config `--nms-iou 0.2 --suppression linear --vote-iou 0.4`).
Run it with nothing else on the machine: the times are wall-clock."""
import argparse, json, os, resource, statistics as st, subprocess, sys, tempfile, time
ap = argparse.ArgumentParser()
for a in ("old", "new", "model", "root", "out"):
    ap.add_argument(a)
ap.add_argument("--old-model")
ap.add_argument("--old-flags", default="--nms-iou 0.4")
ap.add_argument("--new-flags", default="--nms-iou 0.4")
args = ap.parse_args()
old, new, model, root, out = args.old, args.new, args.model, args.root, args.out
models = {"old": args.old_model or model, "new": model}
flags = {"old": args.old_flags.split(), "new": args.new_flags.split()}
tmp = tempfile.mkdtemp()
names = [l.strip() for l in open(f"{root}/ImageSets/Main/val.txt") if l.strip()]
res = {"old": {"ms": [], "cpu_ms": []}, "new": {"ms": [], "cpu_ms": []}}
load0 = open("/proc/loadavg").read().split()[:3]
for rep in range(2):
    for n in names:
        for tag, b in (("old", old), ("new", new)):
            cmd = [b, "localize", "--quiet", "--model", models[tag], "--image",
                   f"{root}/JPEGImages/{n}.jpg", "--all", "--threshold", "0.05", "--grid-stride",
                   "0.25", *flags[tag], "--threads", "2", "--json", os.path.join(tmp, f"{tag}.json")]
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
report = {"what": f"localize --all on each BCCD val photo ({len(names)}, twice), --threads 2",
          "models": models, "flags": {t: " ".join(f) for t, f in flags.items()},
          "cpu": cpu, "cores": os.cpu_count(), "load_average_start": load0, "load_average_end": load1,
          "date": time.strftime("%Y-%m-%d"), "old": summary["old"], "new": summary["new"],
          "speedup_median": summary["old"]["median_ms"] / summary["new"]["median_ms"]}
json.dump(report, open(out, "w"), indent=2)
print(json.dumps(report, indent=2))
