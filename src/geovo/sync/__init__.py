"""Time synchronisation of a VO trajectory with a GPS log (METHOD §3).

The unknown is tau, the GPS time of camera frame 0: the VO position at GPS time
t is ``p_vo(t - tau)``. Travelled distances over GPS intervals do not depend on
how the two frames are rotated, so tau is found before any spatial alignment by
minimising the mean squared difference of the per-interval distances,
``J(tau) = mean_j (||p_vo(g_{j+1} - tau) - p_vo(g_j - tau)|| - ds_gps_j)^2`` over
the GPS intervals that lie fully inside the shifted VO time span.

How the coarse scan stays fast and exact
----------------------------------------
A million VO poses against 100,000 fixes gives a default range of ~10^5 s, i.e.
~2 million grid offsets of half a frame; a per-offset loop would cost ~10^11
interpolations. The scan therefore works on a uniform offset grid
``tau_k = k h`` whose step h divides the median GPS interval (h is the requested
step rounded down to ``median_gps_dt / integer``). Each GPS time is written as
``g = n h + r`` (integer n, phase r in [0, h)). For a fixed phase r the VO is
sampled once at ``m h + r`` for every integer m; the VO position at ``g_j - tau_k``
is then exactly the sample ``m = n_j - k``, so no approximation is made - the
samples *are* the linear interpolation sync_cost uses. Intervals with the same
(start phase, end phase, length in steps, start index mod P) form a group, P being
the number of steps per median GPS interval. For a group, J's numerator splits
into ``sum d^2 - 2 sum a d + sum a^2`` over the overlapping intervals, with
``a(m)`` the distance between VO samples m and m + length (0 where invalid):
- which intervals overlap at offset k is a contiguous block of start indices
  (the VO span is an interval), so the count and ``sum d^2`` are range sums over
  a cumulative histogram, O(K);
- ``sum a^2`` and ``sum a d`` are cross-correlations of the GPS impulse trains
  (1 and d at each start index) with ``a^2`` and ``a``. Start indices of a group
  are P apart, so the correlation is done polyphase: the GPS train at the coarse
  index n // P against the P sub-sequences ``a[P w + sigma]``, with real FFTs of
  length ~ (GPS span + VO span) / median GPS interval (P times shorter than on
  the fine grid), summed in the frequency domain; lags without overlap are
  masked so the circular FFT cannot alias them.
GPS logged at whole seconds (the normal case) has one phase and one group per
distinct gap length. Groups too small to pay for their FFTs (e.g. a few gaps) are
summed directly (one reversed slice of the same samples per interval), and intervals touching a
phase that only one fix has are evaluated by plain interpolation. Grid values
equal ``sync_cost`` up to FFT round-off (measured 1e-14..1e-12 relative on 10^6
poses x 10^5 fixes; tested to 1e-9). Irregular GPS times (every fix its own
phase) fall back to the direct scan: exact and fine for ordinary logs, but slow
for 10^5 jittered fixes over a huge range; narrow ``offset_range_s`` then.

What the scan covers, and clocks
--------------------------------
Only offsets where some GPS interval can lie inside the shifted VO span are scanned:
interval j fits for tau in [g_{j+1} - t_N, g_j - t_0], and the union of those ranges is at
most (fixes x VO span) long, whatever the requested range or the gaps in the log. It is
scanned in blocks (ranges closer than the VO span merged), each with only the fixes that
can overlap inside it, so a one-year gap or a range of +-1e9 s costs what the data cost.
Scans that would still exceed 10^7 offsets get a coarse first pass (the same scan at the
median GPS interval, then the fine grid around its lowest basins, `_scan_coarse_fine`);
a VO span of more than 10^7 samples, or a coarse scan still above the cap, is refused in
words. All of it
runs in times relative to the first VO and GPS time: phase keys, the grid and the
refinement's tolerance would otherwise degrade at epoch magnitudes (~1.7e9 s).

Refinement: bounded scalar search within one grid step of the coarse minimum, on
the intervals that stay inside over that whole bracket. The mean over a set that
changes with tau jumps wherever an interval enters or leaves the VO span (at
whole-second offsets for whole-second GPS); such a jump must not pose as the
minimum. The reported cost is J at the refined tau, by the definition above. The chosen
basin is then refined on the scale-free J_s (``refine`` module docstring, 5.), which a VO
scale error does not bias.

Layout: ``basics`` (interpolation, step lengths, input checks), ``scan`` (J and its
exact fast scan), ``refine`` (the offset search: range, scan, candidates and their
second opinion from fix-quality-weighted Δs and a rigid fit of positions, refinement,
warnings),
``interval`` (the offset's 95 % interval), ``clock`` (affine clock from Δs) and
``positions`` (the affine clock refined on positions, METHOD §8).
"""

from __future__ import annotations

from geovo.sync.basics import (
    increments,
    interpolate_positions,
    step_lengths_m,
    turn_angles_deg,
)
from geovo.sync.clock import ClockFit, estimate_offset_affine
from geovo.sync.interval import offset_confidence
from geovo.sync.refine import OffsetCandidate, SyncResult, estimate_offset
from geovo.sync.scan import scan_curve, sync_cost

__all__ = [
    "ClockFit",
    "OffsetCandidate",
    "SyncResult",
    "estimate_offset",
    "estimate_offset_affine",
    "increments",
    "interpolate_positions",
    "offset_confidence",
    "scan_curve",
    "step_lengths_m",
    "sync_cost",
    "turn_angles_deg",
]
