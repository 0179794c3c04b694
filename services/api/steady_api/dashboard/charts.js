// Line charts on a <canvas>: axes with round ticks, one polyline per series, a legend and a hover
// read-out. No library. Each chart records how many points it drew in canvas.dataset.points.
(function (global) {
  "use strict";

  const PAD = { left: 58, right: 14, top: 26, bottom: 34 };
  const FONT = '11px system-ui, -apple-system, "Segoe UI", Roboto, Arial, sans-serif';

  // A round step (1, 2 or 5 times a power of ten) splitting `range` into about `count` parts.
  function niceStep(range, count) {
    const raw = range / Math.max(count, 1);
    const power = Math.pow(10, Math.floor(Math.log10(raw)));
    const unit = raw / power;
    const nice = unit < 1.5 ? 1 : unit < 3 ? 2 : unit < 7 ? 5 : 10;
    return nice * power;
  }

  function ticks(min, max, count) {
    if (!(max > min)) return [min];
    const step = niceStep(max - min, count);
    const out = [];
    for (let v = Math.ceil(min / step) * step; v <= max + step * 1e-9; v += step) {
      out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    }
    return out;
  }

  function formatNumber(v) {
    if (!Number.isFinite(v)) return String(v);
    const a = Math.abs(v);
    if (a >= 1e6) return (v / 1e6).toFixed(a >= 1e7 ? 0 : 1) + "M";
    if (a >= 1e4) return (v / 1e3).toFixed(a >= 1e5 ? 0 : 1) + "k";
    if (a >= 100 || a === 0) return v.toFixed(0);
    if (a >= 1) return v.toFixed(2).replace(/\.?0+$/, "");
    return v.toPrecision(2);
  }

  class LineChart {
    // options: {xLabel, emptyText}
    constructor(canvas, options) {
      this.canvas = canvas;
      this.options = Object.assign({ xLabel: "steps", emptyText: "no data yet" }, options || {});
      this.series = [];
      this.hoverX = null;
      this.frame = 0;
      canvas.addEventListener("mousemove", (e) => {
        const rect = canvas.getBoundingClientRect();
        this.hoverX = e.clientX - rect.left;
        this.schedule();
      });
      canvas.addEventListener("mouseleave", () => {
        this.hoverX = null;
        this.schedule();
      });
      if (global.ResizeObserver) new ResizeObserver(() => this.schedule()).observe(canvas);
      global.addEventListener("resize", () => this.schedule());
    }

    // series: [{label, color, points: [[x, y], ...], dashed}]
    setSeries(series) {
      this.series = series.map((s) => ({
        ...s,
        points: (s.points || []).filter((p) => Number.isFinite(p[0]) && Number.isFinite(p[1])),
      }));
      this.canvas.dataset.points = String(this.series.reduce((n, s) => n + s.points.length, 0));
      this.schedule();
    }

    schedule() {
      if (this.frame) return;
      this.frame = global.requestAnimationFrame(() => {
        this.frame = 0;
        this.draw();
      });
    }

    draw() {
      const canvas = this.canvas;
      const rect = canvas.getBoundingClientRect();
      const dpr = global.devicePixelRatio || 1;
      const width = Math.max(rect.width, 50);
      const height = Math.max(rect.height, 50);
      if (canvas.width !== Math.round(width * dpr) || canvas.height !== Math.round(height * dpr)) {
        canvas.width = Math.round(width * dpr);
        canvas.height = Math.round(height * dpr);
      }
      const ctx = canvas.getContext("2d");
      ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
      ctx.clearRect(0, 0, width, height);
      ctx.font = FONT;

      const all = this.series.flatMap((s) => s.points);
      const plotW = width - PAD.left - PAD.right;
      const plotH = height - PAD.top - PAD.bottom;
      if (!all.length || plotW < 10 || plotH < 10) {
        ctx.fillStyle = "#66707c";
        ctx.textAlign = "center";
        ctx.fillText(this.options.emptyText, width / 2, height / 2);
        return;
      }
      let xMin = Math.min(...all.map((p) => p[0]));
      let xMax = Math.max(...all.map((p) => p[0]));
      let yMin = Math.min(...all.map((p) => p[1]));
      let yMax = Math.max(...all.map((p) => p[1]));
      if (xMax === xMin) { xMin -= 1; xMax += 1; }
      if (yMax === yMin) {
        const d = Math.abs(yMin) * 0.1 || 1;
        yMin -= d; yMax += d;
      } else {
        const margin = (yMax - yMin) * 0.05;
        yMin -= margin; yMax += margin;
      }
      const sx = (x) => PAD.left + ((x - xMin) / (xMax - xMin)) * plotW;
      const sy = (y) => PAD.top + (1 - (y - yMin) / (yMax - yMin)) * plotH;

      // grid and tick labels
      ctx.strokeStyle = "#e6e9ee";
      ctx.fillStyle = "#66707c";
      ctx.lineWidth = 1;
      ctx.textAlign = "right";
      ctx.textBaseline = "middle";
      for (const t of ticks(yMin, yMax, 5)) {
        const y = Math.round(sy(t)) + 0.5;
        ctx.beginPath(); ctx.moveTo(PAD.left, y); ctx.lineTo(PAD.left + plotW, y); ctx.stroke();
        ctx.fillText(formatNumber(t), PAD.left - 6, y);
      }
      ctx.textAlign = "center";
      ctx.textBaseline = "top";
      for (const t of ticks(xMin, xMax, Math.max(2, Math.floor(plotW / 90)))) {
        const x = Math.round(sx(t)) + 0.5;
        ctx.beginPath(); ctx.moveTo(x, PAD.top); ctx.lineTo(x, PAD.top + plotH); ctx.stroke();
        ctx.fillText(formatNumber(t), x, PAD.top + plotH + 5);
      }
      ctx.fillText(this.options.xLabel, PAD.left + plotW / 2, PAD.top + plotH + 19);
      ctx.strokeStyle = "#9aa4af";
      ctx.strokeRect(PAD.left + 0.5, PAD.top + 0.5, plotW, plotH);

      // series
      ctx.save();
      ctx.beginPath();
      ctx.rect(PAD.left, PAD.top, plotW, plotH);
      ctx.clip();
      for (const s of this.series) {
        if (!s.points.length) continue;
        ctx.strokeStyle = s.color;
        ctx.fillStyle = s.color;
        ctx.lineWidth = 1.6;
        ctx.setLineDash(s.dashed ? [5, 4] : []);
        ctx.beginPath();
        s.points.forEach((p, i) => (i ? ctx.lineTo(sx(p[0]), sy(p[1])) : ctx.moveTo(sx(p[0]), sy(p[1]))));
        ctx.stroke();
        ctx.setLineDash([]);
        if (s.points.length < 40 || s.dashed) {
          for (const p of s.points) {
            ctx.beginPath(); ctx.arc(sx(p[0]), sy(p[1]), 2.4, 0, 2 * Math.PI); ctx.fill();
          }
        }
      }
      ctx.restore();

      // legend (label and latest value)
      ctx.textBaseline = "middle";
      ctx.textAlign = "left";
      let lx = PAD.left;
      for (const s of this.series) {
        const last = s.points.length ? s.points[s.points.length - 1][1] : null;
        const text = `${s.label}${last === null ? " (none)" : ": " + formatNumber(last)}`;
        ctx.strokeStyle = s.color;
        ctx.lineWidth = 2;
        ctx.setLineDash(s.dashed ? [4, 3] : []);
        ctx.beginPath(); ctx.moveTo(lx, 11); ctx.lineTo(lx + 18, 11); ctx.stroke();
        ctx.setLineDash([]);
        ctx.fillStyle = "#1d232b";
        ctx.fillText(text, lx + 22, 11);
        lx += 22 + ctx.measureText(text).width + 16;
      }

      // hover read-out: the point of each series nearest to the cursor's step
      if (this.hoverX !== null && this.hoverX >= PAD.left && this.hoverX <= PAD.left + plotW) {
        const xv = xMin + ((this.hoverX - PAD.left) / plotW) * (xMax - xMin);
        const rows = [];
        for (const s of this.series) {
          if (!s.points.length) continue;
          let best = s.points[0];
          for (const p of s.points) if (Math.abs(p[0] - xv) < Math.abs(best[0] - xv)) best = p;
          rows.push([s, best]);
          ctx.fillStyle = s.color;
          ctx.beginPath(); ctx.arc(sx(best[0]), sy(best[1]), 4, 0, 2 * Math.PI); ctx.fill();
        }
        ctx.strokeStyle = "rgba(0,0,0,0.25)";
        ctx.beginPath(); ctx.moveTo(this.hoverX, PAD.top); ctx.lineTo(this.hoverX, PAD.top + plotH); ctx.stroke();
        const lines = rows.map(([s, p]) => `${s.label}: ${formatNumber(p[1])} @ ${formatNumber(p[0])}`);
        const boxW = Math.max(...lines.map((l) => ctx.measureText(l).width)) + 12;
        const boxX = Math.min(this.hoverX + 10, width - boxW - 4);
        ctx.fillStyle = "rgba(255,255,255,0.92)";
        ctx.strokeStyle = "#9aa4af";
        ctx.fillRect(boxX, PAD.top + 4, boxW, lines.length * 15 + 8);
        ctx.strokeRect(boxX + 0.5, PAD.top + 4.5, boxW, lines.length * 15 + 8);
        ctx.fillStyle = "#1d232b";
        lines.forEach((l, i) => ctx.fillText(l, boxX + 6, PAD.top + 12 + i * 15));
      }
    }
  }

  global.SteadyCharts = { LineChart, ticks, formatNumber };
})(window);
