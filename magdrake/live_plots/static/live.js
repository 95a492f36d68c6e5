// The live plot page: fetch the chart layout, then poll /data for the rows after those we have and
// append them to one uPlot chart per signal group.  window.magdrakeLive exposes the state (tests).
(() => {
  const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
                  "#7f7f7f", "#bcbd22"];
  const POLL_MS = 250;
  const live = window.magdrakeLive = {run: -1, rows: 0, points: 0, polls: 0, charts: [], error: ""};
  const status = document.getElementById("status");
  let layout = null, columns = [];  // columns[k]: [t], then each series in order

  function width() { return Math.max(320, Math.min(620, Math.floor((window.innerWidth - 80) / 2))); }

  // Tick labels with as many decimals as the tick spacing needs (uPlot's default rounds small
  // ranges such as 2.1580 to 2.1583 mT to one repeated label).
  function ticks(u, splits) {
    const step = splits.length > 1 ? Math.abs(splits[1] - splits[0]) : Math.abs(splits[0] || 1);
    const dec = step > 0 ? Math.max(0, Math.min(9, 1 - Math.floor(Math.log10(step)))) : 0;
    return splits.map(v => v == null ? "" : (Math.abs(v) < step / 2 ? 0 : v).toFixed(dec));
  }

  function build(lay) {
    const box = document.getElementById("charts");
    for (const c of live.charts) c.destroy();
    box.innerHTML = "";
    live.charts = [];
    layout = lay;
    document.getElementById("title").textContent = "magdrake live plots" + (lay.title ? ": " + lay.title : "");
    const n = lay.charts.reduce((a, c) => a + c.series.length, 0);
    columns = Array.from({length: n + 1}, () => []);
    let k = 1;
    for (const chart of lay.charts) {
      const div = document.createElement("div");
      div.className = "chart";
      box.appendChild(div);
      const series = [{label: "t [s]"}].concat(chart.series.map((s, i) => (
        {label: s, stroke: COLORS[i % COLORS.length], width: 1.5, spanGaps: false})));
      const data = [columns[0]].concat(chart.series.map((_, i) => columns[k + i]));
      k += chart.series.length;
      const u = new uPlot({
        title: chart.title + (chart.unit ? " [" + chart.unit + "]" : ""), width: width(), height: 230,
        scales: {x: {time: false}}, series,
        axes: [{label: "simulated time [s]"}, {label: chart.unit, size: 96, values: ticks}],
      }, data, div);
      u.magdrakeData = data;
      live.charts.push(u);
    }
    live.rows = 0;
    live.points = 0;
  }

  async function getJSON(url) {
    const r = await fetch(url, {cache: "no-store"});
    if (!r.ok) throw new Error(url + ": HTTP " + r.status);
    return r.json();
  }

  async function poll() {
    try {
      if (layout === null || live.run < 0) {
        const lay = await getJSON("/layout.json");
        if (!lay.charts.length) { setTimeout(poll, POLL_MS); return; }
        build(lay);
        live.run = lay.run;
      }
      const d = await getJSON("/data?run=" + live.run + "&since=" + live.rows);
      live.polls++;
      if (d.run !== live.run) {  // a new run (or thinned rows): start over with its layout
        layout = null;
        live.run = -1;
        setTimeout(poll, 0);
        return;
      }
      if (d.rows.length) {
        for (const row of d.rows)
          for (let j = 0; j < columns.length; j++) columns[j].push(row[j]);
        live.rows += d.rows.length;
        live.points = columns[0].length;
        for (const u of live.charts) u.setData(u.magdrakeData);
        const t = columns[0][columns[0].length - 1];
        status.textContent = "simulated time " + t.toFixed(3) + " s, " + live.rows + " rows (run " + live.run + ")";
      }
      live.error = "";
    } catch (e) {
      live.error = String(e);
      status.textContent = "no connection to the magdrake run (" + e + "); the run may have ended";
    }
    setTimeout(poll, POLL_MS);
  }
  poll();
})();
