"""Reads what benchmarks/run.sh left in OUT_DIR and prints BENCHMARKS.md's table: every
workload of issues #5 and #17 with bidirnet's and PyTorch's figures from the same run, the
ratio, bidirnet's share of the machine's peak (f32 FMA or AMX, measured in the same run by
examples/gemm_bench.rs), the target and whether it is met. Standard library only.

usage: python3 benchmarks/summarize.py OUT_DIR
"""
import json, os, re, sys

out = sys.argv[1]


def load(name):
    p = os.path.join(out, name)
    return json.load(open(p)) if os.path.exists(p) else {}


def text(name):
    p = os.path.join(out, name)
    return open(p).read() if os.path.exists(p) else ""


def grab(pattern, s, scale=1.0):
    m = re.search(pattern, s)
    return float(m.group(1)) * scale if m else None


t2, t1 = load("bidirnet_t2.json"), load("bidirnet_t1.json")
ms = lambda d, k: d.get(k, {}).get("median_ms")
torch_grad = text("torch_grad.txt")
torch = {
    "gemm": grab(r"2048\S*\s.*?(\d+\.\d+) GFLOP/s", text("torch_roofline.txt")),
    "grad": grab(r"t=2 grad .*?median\s+([\d.]+) ms", torch_grad),
    "infer": grab(r"t=2 infer .*?median\s+([\d.]+) ms", torch_grad),
    "lbfgs": grab(r"t=2 lbfgs .*?median\s+([\d.]+) s", text("torch_lbfgs.txt"), 1e3),
    "lbfgs_loss": grab(r"final loss ([\d.]+)", text("torch_lbfgs.txt")),
    "stack": grab(r"median total\s+([\d.]+) s", text("torch_stack.txt"), 1e3),
    "conv": grab(r"conv_features t=2 float32: median ([\d.]+) ms", text("torch_conv.txt")),
}
gemm = t2.get("gemm_2048", {}).get("gflops")
ae = t2.get("ae_loss_grad", {})
ae_share = ae.get("gflops") / gemm if ae and gemm else None
peaks = text("gemm_peaks.txt")
fma_peak = grab(r"f32 FMA peak \(registers\)\s+([\d.]+)", peaks)
amx_peak = grab(r"AMX bf16 peak \(registers\)\s+([\d.]+)", peaks)


def bench_share(name):
    """gemm_bench's median per-rep % of peak (on-CPU) for one of its lines, as a fraction."""
    m = re.search(r"^" + re.escape(name) + r"\s+wall.*% of peak\s+(\d+) /\s+(\d+) /\s+(\d+)", peaks, re.M)
    return int(m.group(2)) / 100 if m else None


def share(gflops, peak):
    return None if gflops is None or not peak else gflops / peak


def pct(v):
    return "" if v is None else f"{100 * v:.0f}%"


rss_kb = grab(r"Maximum resident set size \(kbytes\): (\d+)", text("office_time.txt"))
loc = load("localize640.json")
loc_median = loc.get("time_ms", {}).get("median")


def f(v, unit="ms", digits=1):
    return "not measured" if v is None else f"{v:.{digits}f} {unit}".strip()


def ratio(peer, ours):
    return None if peer is None or ours is None else peer / ours


def verdict(ok):
    return "—" if ok is None else ("met" if ok else "**not met**")


rows = []


def row(workload, ours, peer, r, target, ok, peak=None):
    rows.append(f"| {workload} | {ours} | {peer} | {r} | {pct(peak)} | {target} | {verdict(ok)} |")


r = ratio(torch["grad"], ms(t2, "ae_loss_grad"))
row("sparse AE loss + gradient, 2500→300, N = 2018", f(ms(t2, "ae_loss_grad")),
    f(torch["grad"]), f(r, "×", 2), "≥ 1.5× PyTorch", None if r is None else r >= 1.5,
    share(ae.get("gflops"), fma_peak))
row("… as a share of the measured GEMM roofline",
    f(ae.get("gflops"), "GFLOP/s") + (f" ({100 * ae_share:.0f}%)" if ae_share else ""),
    "", "", "≥ 75% of gemm_2048", None if ae_share is None else ae_share >= 0.75)
r = ratio(torch["infer"], ms(t2, "infer_1000_blocks"))
row("forward pass, 1000 blocks, 2500-300-300-8", f(ms(t2, "infer_1000_blocks"), "ms", 2),
    f(torch["infer"], "ms", 2), f(r, "×", 2), "≥ 1.5× PyTorch", None if r is None else r >= 1.5)
ours_lb = ms(t2, "lbfgs_200")
r = ratio(torch["lbfgs"], ours_lb)
lb_loss = t2.get("lbfgs_200", {}).get("final_loss")
loss_ok = None if lb_loss is None or torch["lbfgs_loss"] is None else lb_loss <= torch["lbfgs_loss"] * (1 + 1e-4)
lb_evals = t2.get("lbfgs_200", {}).get("evaluations")
torch_evals = grab(r"200 iters / (\d+) evals", text("torch_lbfgs.txt"))
row(f"200 L-BFGS iterations (m = 10); final loss {f(lb_loss, '', 4)} vs {f(torch['lbfgs_loss'], '', 4)}, "
    f"{lb_evals} vs {None if torch_evals is None else int(torch_evals)} evaluations",
    f(None if ours_lb is None else ours_lb / 1e3, "s", 2), f(None if torch["lbfgs"] is None else torch["lbfgs"] / 1e3, "s", 2),
    f(r, "×", 2), "≥ 2× PyTorch, loss as low", None if r is None or loss_ok is None else (r >= 2 and loss_ok))
r = ratio(torch["stack"], ms(t2, "office"))
row("whole stack, 50 L-BFGS iterations per stage (`office`)",
    f(None if ms(t2, "office") is None else ms(t2, "office") / 1e3, "s", 2),
    f(None if torch["stack"] is None else torch["stack"] / 1e3, "s", 2), f(r, "×", 2), "(no target)", None)
row("f32 GEMM 2048³ (the roofline)", f(gemm, "GFLOP/s"), f(torch["gemm"], "GFLOP/s"),
    f(ratio(gemm, torch["gemm"]), "×", 2), "(reference)", None, share(gemm, fma_peak))
g32 = bench_share("f32 2048^3")
row("… f32 GEMM 2048³ on-CPU, per rep between two peak runs (`gemm_bench`)", "", "", "",
    "≥ 85% of the f32 peak", None if g32 is None else g32 >= 0.85, g32)
row("localizer, median time to find an object in a 640×480 scene", f(loc_median, "ms"),
    "thesis: 1–13 s", "", "< 20 ms", None if loc_median is None else loc_median < 20)
row("peak memory of `bidirnet office`", f(None if rss_kb is None else rss_kb / 1024, "MB", 0),
    "", "", "< 300 MB", None if rss_kb is None else rss_kb / 1024 < 300)
conv = t2.get("conv_features", {})
r = ratio(torch["conv"], ms(t2, "conv_features"))
conv_share = conv.get("gflops") / gemm if conv.get("gflops") and gemm else None
row("conv features, 32 RGB 64×64 images, K = 400 8×8 filters, 2×2 mean pooling",
    f(ms(t2, "conv_features")), f(torch["conv"]), f(r, "×", 2), "≥ 1.5× PyTorch",
    None if r is None else r >= 1.5, share(conv.get("gflops"), fma_peak))
row("… as a share of the measured GEMM roofline",
    f(conv.get("gflops"), "GFLOP/s") + (f" ({100 * conv_share:.0f}%)" if conv_share else ""),
    "", "", "≥ 70% of gemm_2048", None if conv_share is None else conv_share >= 0.70)
s1, s2 = ms(t1, "ae_loss_grad"), ms(t2, "ae_loss_grad")
sc = ratio(s1, s2)
row("thread scaling of the loss + gradient (1 → 2 threads)", f"{f(s1)} → {f(s2)}", "",
    f(sc, "×", 2), "≥ 1.7×", None if sc is None else sc >= 1.7)

torch_bf16 = {
    "gemm": grab(r"2048\S*\s.*?(\d+\.\d+) GFLOP/s", text("torch_roofline_bf16.txt")),
    "grad": grab(r"t=2 grad .*?median\s+([\d.]+) ms", text("torch_grad_bf16.txt")),
    "infer": grab(r"t=2 infer .*?median\s+([\d.]+) ms", text("torch_grad_bf16.txt")),
    "stack": grab(r"median total\s+([\d.]+) s", text("torch_stack_bf16.txt"), 1e3),
}
for p, amx_share in (("bf16", 1.0), ("bf16x3", 1 / 3)):
    tp = load(f"bidirnet_t2_{p}.json")
    g = tp.get("gemm_2048", {}).get("gflops")
    row(f"{p} GEMM 2048³ (A and B packed per call); PyTorch: bf16 tensors", f(g, "GFLOP/s"),
        f(torch_bf16["gemm"], "GFLOP/s"), f(ratio(g, torch_bf16["gemm"]), "×", 2),
        "≥ 2500 GFLOP/s", None if g is None else g >= 2500,
        share(g, None if amx_peak is None else amx_share * amx_peak))
    gb = bench_share(f"{p} 2048^3 (B packed)")
    row(f"… {p} GEMM 2048³ with B packed once, on-CPU (`gemm_bench`)", "", "", "", "(share of the AMX peak)", None, gb)
    ours = ms(tp, "ae_loss_grad")
    r = ratio(torch["grad"], ours)
    row(f"{p} sparse AE loss + gradient; PyTorch f32", f(ours), f(torch["grad"]), f(r, "×", 2),
        "≥ 4× PyTorch f32", None if r is None else r >= 4,
        share(tp.get("ae_loss_grad", {}).get("gflops"), None if amx_peak is None else amx_share * amx_peak))
    r = ratio(torch_bf16["grad"], ours)
    row(f"… against PyTorch bf16 (autocast)", "", f(torch_bf16["grad"]), f(r, "×", 2),
        "≥ 1.5× PyTorch bf16", None if r is None else r >= 1.5)
    ours = ms(tp, "office")
    r = ratio(torch["stack"], ours)
    row(f"{p} whole stack (`office`); PyTorch f32", f(None if ours is None else ours / 1e3, "s", 2),
        f(None if torch["stack"] is None else torch["stack"] / 1e3, "s", 2), f(r, "×", 2),
        "≥ 3× PyTorch f32", None if r is None else r >= 3)
    r = ratio(torch_bf16["stack"], ours)
    row(f"… against PyTorch bf16 (autocast)", "",
        f(None if torch_bf16["stack"] is None else torch_bf16["stack"] / 1e3, "s", 2), f(r, "×", 2),
        "(no target)", None)
r = ratio(torch_bf16["infer"], ms(t2, "infer_1000_blocks"))
row("forward pass, 1000 blocks (bidirnet f32); PyTorch bf16 (autocast)", f(ms(t2, "infer_1000_blocks"), "ms", 2),
    f(torch_bf16["infer"], "ms", 2), f(r, "×", 2), "(no target)", None)

print("| workload | bidirnet | PyTorch (same run) | ratio | bidirnet % of peak | target | |")
print("|---|---|---|---|---|---|---|")
print("\n".join(rows))
print()
print("Other bidirnet workloads (2 threads, median): " + ", ".join(
    f"{k} {v['median_ms']:.2f} ms" + (f" ({v['gflops']:.0f} GFLOP/s)" if v.get("gflops") else "")
    for k, v in sorted(t2.items()) if k in ("softmax_loss_grad", "finetune_loss_grad", "extract_1000_blocks")))
for p in ("bf16", "bf16x3"):
    ft = load(f"bidirnet_t2_{p}.json").get("finetune_loss_grad")
    if ft:
        print(f"finetune_loss_grad in {p}: {ft['median_ms']:.2f} ms ({ft.get('gflops', 0):.0f} GFLOP/s).")
if fma_peak and amx_peak:
    print(f"Peaks in this run (register-only loops, best of 10, 2 threads): f32 FMA {fma_peak:.0f} GFLOP/s, "
          f"AMX bf16 {amx_peak:.0f} GFLOP/s (bf16x3 counts a third of it). The % column divides wall-clock "
          f"GFLOP/s by them, except the gemm_bench rows (on-CPU, per rep).")
if loc:
    print(f"Localizer on 640×480: detection rate {100 * loc['detection_rate']:.1f}% of {loc['searches']} searches; "
          f"time to find min {loc['time_ms']['min']:.1f} / median {loc['time_ms']['median']:.1f} / "
          f"p90 {loc['time_ms']['p90']:.1f} / max {loc['time_ms']['max']:.1f} ms.")
