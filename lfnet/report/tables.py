"""The report's analysis tables: does each network beat its warp, and what its residual looks like."""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["residual_blocks", "verdict_blocks"]


def verdict_blocks(splits, metrics, per_lf, diff_to) -> list[tuple]:
    """Does each network beat the warp it corrects? Mean differences and the share of light fields improved."""
    title = ("h2", "Does the CNN beat warping alone?")
    if not diff_to:
        return [title, ("p", "No network method with a matching warp-only method was evaluated.")]
    by_key = {(r["split"], r["method"], r["index"]): r for r in per_lf}
    rows = []
    for net, base in diff_to.items():
        for s in splits:
            pairs = [
                (float(r["psnr"]), float(by_key[(s, base, r["index"])]["psnr"]))
                for (sp, m, _), r in by_key.items()
                if sp == s and m == net and (s, base, r["index"]) in by_key
            ]
            d_psnr = metrics[s][net]["psnr"]["mean"] - metrics[s][base]["psnr"]["mean"]
            d_ssim = metrics[s][net]["ssim"]["mean"] - metrics[s][base]["ssim"]["mean"]
            better = sum(a > b for a, b in pairs) / len(pairs) if pairs else float("nan")
            verdict = "**yes**" if d_psnr > 0 and d_ssim > 0 and better > 0.5 else "no"
            rows.append([net, s, f"{d_psnr:+.3f}", f"{d_ssim:+.4f}", f"{100 * better:.0f} %", verdict])
    return [
        title,
        (
            "p",
            "Each network against the warp it corrects (same heuristic and refinement), on the same light fields: "
            "the change of the mean PSNR (dB) and SSIM, and the share of light fields whose PSNR improves. A "
            "network counts as beating warping alone when both means rise and more than half the light fields "
            "improve.",
        ),
        ("table", ["network", "split", "Δ PSNR", "Δ SSIM", "light fields improved", "beats the warp"], rows),
    ]


def residual_blocks(diag: Mapping | None) -> list[tuple]:
    """The table of ``scripts/residual_diagnostics.py``'s ``residuals.json`` (nothing when it was not run)."""
    if not diag:
        return []
    rows = [
        [name, split, f"{s['needed_abs']:.4f}", f"{s['added_abs']:.4f}", f"{s['amplitude']:.2f}",
         f"{s['correlation']:+.3f}", f"{100 * s['mse_gain']:+.2f} %", f"{s['best_scale']:.2f}",
         f"{100 * s['scaled_gain']:+.2f} %", s["n"]]
        for split, per in diag["splits"].items()
        for name, s in per.items()
    ]  # fmt: skip
    return [
        ("h3", "What the residual is made of (residuals.json)"),
        (
            "p",
            "Medians over light fields, reference view excluded (lfnet.evaluation.residuals): the mean |target − warp| "
            "a perfect network would add (needed), the mean |residual| the network adds (added), their ratio "
            "(amplitude), the cosine similarity of the two (correlation), the share of the warp's squared error "
            "the network removes, and the share the same residual would remove at its best single scale "
            "(per light field, correlation²). A collapsed but right residual has a small amplitude and a best "
            "scale ≫ 1; a residual that is mostly noise has a correlation near 0.",
        ),
        (
            "table",
            [
                "network",
                "split",
                "needed",
                "added",
                "amplitude",
                "correlation",
                "MSE removed",
                "best scale",
                "MSE removed at best scale",
                "n",
            ],
            rows,
        ),
    ]
