// Steady dashboard: runs, their workers, live learning curves and lifecycle buttons, over the REST api.
// The token is pasted once and kept in localStorage; every call sends it as a bearer token. Live updates
// come from the run's server-sent events (read with fetch, since EventSource cannot send headers),
// backed by polling. The DOM is built with textContent only: nothing from the server becomes HTML.
(function () {
  "use strict";

  const API = "api/v1";
  const TOKEN_KEY = "steady.token";
  const POLL_MS = 2000; // without a live event stream
  const POLL_LIVE_MS = 5000; // with one: events trigger refreshes, polling only backs them up
  const POLL_HIDDEN_MS = 30000; // while the tab is in the background
  const MAX_POINTS = 600;
  const MAX_EVENTS = 60;

  // Which metric series each chart draws (names from steady_api.series: training episodes are
  // "episode/...", deterministic evaluation episodes "eval/...").
  const CHARTS = {
    return: [
      { label: "train", name: "episode/return", color: "#1f6feb" },
      { label: "eval", name: "eval/return", color: "#d9480f", dashed: true },
    ],
    continuity: [
      { label: "train", name: "episode/continuity_cost", color: "#2b8a3e" },
      { label: "eval", name: "eval/continuity_cost", color: "#ae3ec9", dashed: true },
    ],
    intervention: [
      { label: "train", name: "episode/intervention_rate", color: "#e8590c" },
    ],
  };
  const METRIC_NAMES = Object.values(CHARTS).flat().map((c) => c.name);
  // The update-to-data ratio against the schedule's, the actors' lead and wait (SAC), the training
  // episodes cut short, a PPO/A2C learner's round counters and the metrics of its last update (each
  // shown when reported, as a counter or else as a metric).
  const UPDATE_NAMES = [
    "train/updates_per_step", "train/scheduled_updates_per_step", "learner/owed_updates",
    "lead/max_lead_steps", "lead/max_steps", "lead/actor_wait_s", "rollout/cut_episodes",
    "rollout/intervention_rate", "rollout/intervention_rate_last10", "interventions/steps",
    "rollout/rounds", "rollout/stragglers", "rollout/stale", "rollout/incomplete", "rollout/oversized",
    "rollout/surplus", "rollout/refused",
    "rollout/last_round_workers", "rollout/last_round_stragglers", "rollout/last_round_wait_s",
    "train/approx_kl", "train/clip_fraction", "train/explained_variance", "train/std",
    "train/policy_gradient_loss", "train/policy_loss", "train/value_loss", "train/entropy_loss", "train/loss",
  ];
  const ACTION_WORDS = {
    start: "starting", pause: "pausing", resume: "resuming", stop: "stopping", estop: "emergency stop",
  };
  const STATUS_TEXT = {
    400: "Bad Request", 401: "Unauthorized", 403: "Forbidden", 404: "Not Found", 409: "Conflict",
    413: "Content Too Large", 422: "Unprocessable Content", 429: "Too Many Requests",
    500: "Internal Server Error", 502: "Bad Gateway", 503: "Service Unavailable",
  };

  const $ = (id) => document.getElementById(id);
  const state = {
    token: localStorage.getItem(TOKEN_KEY) || "",
    runs: [],
    total: 0,
    selected: decodeURIComponent((location.hash.match(/run=([^&]+)/) || [])[1] || "") || null,
    run: null,
    metricsStamp: "",
    checkpointsStamp: "",
    events: null, // AbortController of the event stream
    eventsRun: null,
    live: false,
    timer: 0,
    refreshing: false,
    again: false,
    busy: false,
    soon: 0,
    lastEventId: null,
  };
  const charts = {};

  // -- REST ----------------------------------------------------------------------------------------
  class ApiError extends Error {
    constructor(method, path, status, lines) {
      const phrase = STATUS_TEXT[status] || "";
      super(`${method} ${path}: ${status} ${phrase}`.trim());
      this.status = status;
      this.lines = lines;
    }
  }

  // FastAPI's `detail`: a string, a list of {loc, msg} validation errors, or a mapping.
  function describeDetail(detail) {
    if (detail === null || detail === undefined) return [];
    if (typeof detail === "string") return [detail];
    if (Array.isArray(detail)) {
      return detail.flatMap((item) => {
        if (item && typeof item === "object" && "msg" in item) {
          const loc = Array.isArray(item.loc) ? item.loc.map(String) : [];
          const field = loc[0] === "body" ? loc.slice(1).join(".") : loc.join(".");
          return [field ? `${field}: ${item.msg}` : String(item.msg)];
        }
        return describeDetail(item);
      });
    }
    if (typeof detail === "object") {
      for (const key of ["message", "msg", "reason", "error"]) {
        if (typeof detail[key] === "string") return [detail[key]];
      }
      return [JSON.stringify(detail)];
    }
    return [String(detail)];
  }

  async function errorOf(response, method, path) {
    let lines = [];
    const text = await response.text().catch(() => "");
    try {
      const body = JSON.parse(text);
      lines = describeDetail(body && typeof body === "object" && "detail" in body ? body.detail : body);
      if (body && Array.isArray(body.allowed_actions)) {
        lines.push(`allowed in state ${body.state}: ${body.allowed_actions.join(", ") || "nothing"}`);
      }
    } catch (_) {
      if (text.trim()) lines = [text.trim().slice(0, 500)];
    }
    return new ApiError(method, path, response.status, lines);
  }

  async function api(method, path, options) {
    const headers = { Accept: "application/json" };
    if (state.token) headers.Authorization = `Bearer ${state.token}`;
    let response;
    try {
      response = await fetch(`${API}${path}`, { method, headers, cache: "no-store", ...(options || {}) });
    } catch (err) {
      throw new ApiError(method, path, 0, [`the api did not answer (${err.message || err})`]);
    }
    if (!response.ok) throw await errorOf(response, method, path);
    return response;
  }

  async function getJson(path) {
    const response = await api("GET", path);
    return response.status === 204 ? null : response.json();
  }

  const workersText = (run) => {
    const slots = run.spec && run.spec.workers;
    return run.workers_online === undefined ? show(slots) : `${run.workers_online} / ${show(slots)}`;
  };

  const runPath = (id, ...rest) => ["/runs", encodeURIComponent(id), ...rest].join("/");

  // -- small DOM helpers ---------------------------------------------------------------------------
  function el(tag, props, ...children) {
    const node = document.createElement(tag);
    for (const [key, value] of Object.entries(props || {})) {
      if (key === "class") node.className = value;
      else if (key === "dataset") Object.assign(node.dataset, value);
      else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
      else node.setAttribute(key, value);
    }
    for (const child of children.flat()) {
      if (child === null || child === undefined) continue;
      node.append(child instanceof Node ? child : String(child));
    }
    return node;
  }

  const show = (v) => (v === null || v === undefined || v === "" ? "-" : typeof v === "number" && !Number.isInteger(v) ? Number(v.toPrecision(4)).toString() : String(v));

  function parseTime(value) {
    if (!value) return null;
    // Timestamps without a zone are UTC (the api stores UTC).
    const text = /[zZ]|[+-]\d\d:?\d\d$/.test(value) ? value : `${value}Z`;
    const date = new Date(text);
    return Number.isNaN(date.getTime()) ? null : date;
  }

  function showTime(value) {
    const date = parseTime(value);
    if (!date) return show(value);
    const pad = (n) => String(n).padStart(2, "0");
    return `${date.getFullYear()}-${pad(date.getMonth() + 1)}-${pad(date.getDate())} ` +
      `${pad(date.getHours())}:${pad(date.getMinutes())}:${pad(date.getSeconds())}`;
  }

  function showAgo(value) {
    const date = parseTime(value);
    if (!date) return show(value);
    const s = Math.max(0, (Date.now() - date.getTime()) / 1000);
    if (s < 60) return `${s.toFixed(0)} s ago`;
    if (s < 3600) return `${(s / 60).toFixed(0)} min ago`;
    return showTime(value);
  }

  function showBytes(n) {
    if (typeof n !== "number") return show(n);
    const units = ["B", "KiB", "MiB", "GiB"];
    let i = 0;
    while (n >= 1024 && i < units.length - 1) { n /= 1024; i += 1; }
    return i ? `${n.toFixed(1)} ${units[i]}` : `${n} B`;
  }

  function stateBadge(run) {
    // an e-stopped run says so, whatever state its learner ended in ("finished" alone read as a success)
    const value = run.state;
    const estopped = Boolean(run.estopped);
    const text = estopped ? `${show(value)} (emergency stop)` : show(value);
    const classes = `state state-${value}${estopped ? " state-estopped" : ""}`;
    return el("span", { class: classes, dataset: { state: value || "", estopped: String(estopped) } }, text);
  }

  // -- errors and connection state -----------------------------------------------------------------
  function showError(title, err) {
    $("error-title").textContent = err && err.message ? `${title}: ${err.message}` : title;
    const lines = (err && err.lines) || (err && !(err instanceof ApiError) ? [String(err)] : []);
    $("error-lines").replaceChildren(...lines.map((line) => el("li", {}, line)));
    if (err && err.status === 401) {
      $("error-lines").append(el("li", {}, "Paste a valid token above and press \u201cUse token\u201d."));
    }
    $("error").hidden = false;
  }

  function clearError() {
    $("error").hidden = true;
  }

  function setConnection(kind, text) {
    const node = $("connection");
    node.dataset.state = kind;
    node.textContent = text;
  }

  // -- rendering -----------------------------------------------------------------------------------
  const totalSteps = (run) => run.total_timesteps || (run.spec && run.spec.total_timesteps);

  function progressCell(run) {
    const done = run.num_timesteps;
    const total = totalSteps(run);
    const cell = el("td", { class: "num" }, total ? `${show(done)} / ${total}` : show(done));
    if (total) {
      const bar = el("span");
      bar.style.width = `${Math.min(100, (100 * (done || 0)) / total).toFixed(1)}%`;
      cell.append(el("span", { class: "progress" }, bar));
    }
    return cell;
  }

  // Rows are rebuilt only when what they show changed, so a row keeps its identity between refreshes.
  function keyedRows(body, items, key, build) {
    const old = new Map([...body.children].map((row) => [row.dataset.key, row]));
    const rows = items.map((item) => {
      const signature = JSON.stringify(item);
      const existing = old.get(key(item));
      if (existing && existing.dataset.signature === signature) return existing;
      const row = build(item);
      row.dataset.key = key(item);
      row.dataset.signature = signature;
      return row;
    });
    const same = rows.length === body.children.length && rows.every((row, i) => body.children[i] === row);
    if (!same) body.replaceChildren(...rows);
  }

  function renderRuns() {
    keyedRows($("runs-body"), state.runs, (run) => String(run.id), (run) => {
      const spec = run.spec || {};
      return el(
        "tr",
        { dataset: { runId: String(run.id), state: run.state || "" }, onclick: () => select(String(run.id)) },
        el("td", {}, el("div", {}, show(run.name)), el("div", { class: "muted mono" }, String(run.id))),
        el("td", {}, stateBadge(run)),
        el("td", {}, show(spec.env)),
        progressCell(run),
        el("td", { class: "num" }, show(run.episodes)),
        el("td", { class: "num" }, workersText(run)),
        el("td", {}, showTime(run.created_at)),
      );
    });
    for (const row of $("runs-body").children) row.classList.toggle("selected", row.dataset.runId === state.selected);
    $("runs-empty").hidden = state.runs.length > 0;
    $("runs-count").textContent = state.total > state.runs.length
      ? `${state.runs.length} of ${state.total} shown`
      : `${state.runs.length} run${state.runs.length === 1 ? "" : "s"}`;
  }

  function renderRun() {
    const run = state.run;
    $("run-panel").hidden = !run;
    if (!run) return;
    const spec = run.spec || {};
    $("run-title").textContent = show(run.name);
    $("run-id").textContent = String(run.id);
    $("run-state").replaceWith(Object.assign(stateBadge(run), { id: "run-state" }));
    const facts = [
      ["env", spec.env],
      ["algorithm", spec.algorithm],
      ["exploration", spec.exploration && spec.exploration.name],
      ["workers", workersText(run)],
      ["learner", run.learner_online === undefined ? null : run.learner_online ? "online" : "offline"],
      ["seed", spec.seed],
      ["control Hz", spec.control_hz],
      ["train mode", spec.train_mode],
      ["steps", totalSteps(run) ? `${show(run.num_timesteps)} / ${totalSteps(run)}` : run.num_timesteps],
      ["updates", run.n_updates],
      ["episodes", run.episodes],
      ["weights", run.weights_version],
      ["created", showTime(run.created_at)],
      ["started", showTime(run.started_at)],
      ["finished", showTime(run.finished_at)],
    ];
    renderUpdate(run);
    if (run.estopped) facts.push(["emergency stop", "yes"]);
    if (run.stop_reason) facts.push(["stop reason", run.stop_reason]);
    if (run.error) facts.push(["error", run.error]);
    $("run-facts").replaceChildren(
      ...facts.map(([k, v]) => el("div", {}, el("dt", {}, k), el("dd", { dataset: { fact: k } }, show(v)))),
    );
    // The api says which actions the run's state allows; emergency stop is never greyed out (an
    // illegal one is refused by the api and the reason shown).
    const allowed = Array.isArray(run.allowed_actions) ? run.allowed_actions : null;
    for (const button of document.querySelectorAll("#controls button")) {
      const action = button.dataset.action;
      button.disabled = state.busy || (allowed !== null && action !== "estop" && !allowed.includes(action));
      button.title = button.disabled && !state.busy ? `not allowed while the run is ${run.state}` : button.dataset.help || "";
    }
  }

  function renderUpdate(run) {
    const counters = run.counters || {};
    const metrics = run.metrics || {};
    const facts = UPDATE_NAMES.filter((k) => k in counters || k in metrics).map((k) => [
      k,
      k in counters ? counters[k] : metrics[k],
    ]);
    $("update-title").hidden = $("update-facts").hidden = facts.length === 0;
    $("update-facts").replaceChildren(
      ...facts.map(([k, v]) => el("div", {}, el("dt", {}, k), el("dd", { dataset: { fact: k } }, show(v)))),
    );
  }

  function renderWorkers(workers) {
    const rollouts = workers.some((w) => w.rollouts !== null && w.rollouts !== undefined);
    $("workers-table").classList.toggle("with-rollouts", rollouts);
    keyedRows($("workers-body"), workers, (w) => `${w.slot}:${w.actor_id}`, (w) =>
      el(
        "tr",
        { dataset: { slot: String(w.slot), actorId: String(w.actor_id) } },
        el("td", { class: "num" }, show(w.slot)),
        el("td", { class: "mono" }, show(w.actor_id), w.role === "eval" ? " (eval)" : ""),
        w.refusal
          ? el("td", { class: "refused", title: w.refusal }, el("span", { class: "online no" }), "refused: ", w.refusal)
          : el("td", {}, el("span", { class: `online ${w.online ? "yes" : "no"}` }), w.online ? "online" : "offline"),
        el("td", {}, showAgo(w.last_seen)),
        el("td", { class: "num" }, show(w.steps)),
        el("td", { class: "num" }, show(w.episodes)),
        el("td", { class: "num" }, show(w.weights_version)),
        el("td", { class: "num" }, show(w.last_return)),
        el("td", { class: "num" }, show(w.continuity_cost)),
        el("td", { class: "num on-policy" }, show(w.rollouts)),
        el("td", { class: "num on-policy" }, show(w.stragglers)),
        el("td", { class: "num on-policy" }, show(w.stale)),
        el("td", { class: "num" }, show(w.role === "eval" ? null : w.noise_seed)),
        el("td", { class: "num" }, show(w.role === "eval" ? null : w.noise_resamples)),
      ),
    );
    $("workers-empty").hidden = workers.length > 0;
  }

  function renderCheckpoints(items) {
    const rows = items.map((c) =>
      el(
        "tr",
        {},
        el("td", { class: "mono" }, show(c.name)),
        el("td", { class: "num" }, show(c.num_timesteps)),
        el("td", { class: "num" }, showBytes(c.size)),
        el("td", {}, showTime(c.created_at)),
        el("td", {}, el("button", { type: "button", class: "secondary", onclick: () => download(c.name) }, "download")),
      ),
    );
    $("checkpoints-body").replaceChildren(...rows);
    $("checkpoints-empty").hidden = items.length > 0;
  }

  function renderVideos(items) {
    const rows = items.map((v) =>
      el(
        "tr",
        {},
        el("td", { class: "mono" }, show(v.name)),
        el("td", { class: "num" }, show(v.eval_at_step)),
        el("td", { class: "mono" }, show(v.actor_id)),
        el("td", { class: "num" }, showBytes(v.size_bytes)),
        el("td", {}, el("button", { type: "button", class: "secondary", onclick: () => download(v.name, "videos") }, "download")),
      ),
    );
    $("videos-body").replaceChildren(...rows);
    $("videos-empty").hidden = items.length > 0;
  }

  function renderCharts(series) {
    for (const [key, lines] of Object.entries(CHARTS)) {
      charts[key].setSeries(
        lines.map((line) => ({ label: line.label, color: line.color, dashed: line.dashed, points: series[line.name] || [] })),
      );
    }
  }

  // One line per event; status events (every second) only refresh the page.
  function describeEvent(name, d) {
    if (typeof d !== "object" || d === null) return `${name}: ${d}`;
    const num = (v) => (typeof v === "number" ? SteadyCharts.formatNumber(v) : show(v));
    switch (name) {
      case "state":
        return `state: ${d.previous || "new"} \u2192 ${d.state}${d.detail ? ` (${d.detail})` : ""}`;
      case "episode":
        return `${d.deterministic ? "eval episode" : "episode"}: ${d.actor_id} #${d.episode}, return ` +
          `${num(d.episode_return)}, continuity cost ${num(d.continuity_cost)}` +
          `${d.intervened_steps ? `, ${d.intervened_steps} of ${d.length} steps intervened` : ""}` +
          `, at step ${show(d.run_step)}`;
      case "worker":
        if ("online" in d) return `worker: ${d.actor_id} (slot ${d.slot}) ${d.online ? "online" : "offline"}`;
        return `worker: ${d.actor_id} (slot ${d.slot}) noise seed ${show(d.noise_seed)}`;
      case "learner":
        return `learner: ${d.online ? "online" : "offline"}`;
      case "lagged":
        return `lagged: ${show(d.dropped)} events dropped (this page fell behind)`;
      default:
        return `${name}: ${JSON.stringify(d)}`;
    }
  }

  function addEvent(name, data) {
    if (name === "status") return;
    const when = new Date().toLocaleTimeString();
    const text = describeEvent(name, data);
    const list = $("events");
    list.prepend(el("li", { dataset: { event: name } }, el("span", { class: "when" }, when), text));
    while (list.children.length > MAX_EVENTS) list.lastChild.remove();
  }

  // -- data ----------------------------------------------------------------------------------------
  async function loadRuns() {
    const filter = $("state-filter").value;
    const query = new URLSearchParams({ limit: "100" });
    if (filter) query.set("state", filter);
    const page = await getJson(`/runs?${query}`);
    state.runs = Array.isArray(page) ? page : page.items || [];
    state.total = Array.isArray(page) ? state.runs.length : page.total || state.runs.length;
    renderRuns();
  }

  async function loadRun() {
    const id = state.selected;
    if (!id) {
      state.run = null;
      renderRun();
      return;
    }
    let run;
    try {
      run = await getJson(runPath(id));
    } catch (err) {
      if (err.status === 404) {
        select(null);
        return;
      }
      throw err;
    }
    if (id !== state.selected) return;
    const first = !state.run || String(state.run.id) !== id;
    state.run = run;
    renderRun();
    if (first) connectEvents(id);
    const [workers] = await Promise.all([getJson(runPath(id, "workers")), loadMetrics(run), loadCheckpoints(run)]);
    if (id === state.selected) renderWorkers(Array.isArray(workers) ? workers : workers.items || []);
  }

  async function loadMetrics(run) {
    // Refetched when the learner's counters move, when an episode event arrived (it clears the
    // stamp), and every 10 s regardless.
    const stamp = `${run.id}:${run.num_timesteps}:${run.episodes}:${run.state}:${Math.floor(Date.now() / 10000)}`;
    if (stamp === state.metricsStamp) return;
    const query = new URLSearchParams({ names: METRIC_NAMES.join(","), max_points: String(MAX_POINTS) });
    const data = await getJson(`${runPath(run.id, "metrics")}?${query}`);
    if (String(run.id) !== state.selected) return;
    state.metricsStamp = stamp;
    renderCharts((data && data.series) || {});
  }

  async function loadCheckpoints(run) {
    const stamp = `${run.id}:${run.weights_version}:${run.state}:${Math.floor(Date.now() / 15000)}`;
    if (stamp === state.checkpointsStamp) return;
    const data = await getJson(runPath(run.id, "checkpoints"));
    if (String(run.id) !== state.selected) return;
    state.checkpointsStamp = stamp;
    renderCheckpoints(Array.isArray(data) ? data : (data && data.items) || []);
    const videos = await getJson(runPath(run.id, "videos"));
    if (String(run.id) !== state.selected) return;
    renderVideos(Array.isArray(videos) ? videos : []);
  }

  async function refresh() {
    if (!state.token) {
      setConnection("idle", "no token");
      return;
    }
    if (state.refreshing) {
      state.again = true;
      return;
    }
    state.refreshing = true;
    try {
      await Promise.all([loadRuns(), loadRun()]);
      if (!state.live) setConnection("ok", "connected");
    } catch (err) {
      setConnection("error", err.status ? `error ${err.status}` : "api unreachable");
      if (err.status === 401 || err.status === 403) {
        showError("The api refused the token", err);
        clearTimeout(state.timer);
        state.refreshing = false;
        return;
      }
    }
    state.refreshing = false;
    if (state.again) {
      state.again = false;
      schedule(0);
    } else if (document.hidden) {
      schedule(POLL_HIDDEN_MS); // a background tab polls slowly; it refreshes when shown again
    } else {
      schedule(state.live ? POLL_LIVE_MS : POLL_MS);
    }
  }

  function schedule(delay) {
    clearTimeout(state.timer);
    state.timer = setTimeout(refresh, delay);
  }

  function select(id) {
    state.selected = id;
    state.run = null;
    state.metricsStamp = "";
    state.checkpointsStamp = "";
    history.replaceState(null, "", id ? `#run=${encodeURIComponent(id)}` : location.pathname);
    $("workers-body").replaceChildren();
    $("checkpoints-body").replaceChildren();
    $("videos-body").replaceChildren();
    $("events").replaceChildren();
    $("action-status").textContent = "";
    if (!id) disconnectEvents();
    renderCharts({});
    renderRuns();
    renderRun();
    schedule(0);
  }

  // -- actions -------------------------------------------------------------------------------------
  async function act(action) {
    const run = state.run;
    if (!run || state.busy) return;
    state.busy = true;
    renderRun();
    $("action-status").textContent = `${ACTION_WORDS[action] || action}\u2026`;
    try {
      const response = await api("POST", runPath(run.id, action));
      const updated = await response.json().catch(() => null);
      if (updated && updated.id !== undefined && String(updated.id) === state.selected) state.run = updated;
      clearError();
      $("action-status").textContent = `${action}: now ${show(state.run && state.run.state)} (${new Date().toLocaleTimeString()})`;
    } catch (err) {
      $("action-status").textContent = `${action} refused`;
      showError(`${action[0].toUpperCase()}${action.slice(1)} failed`, err);
    } finally {
      state.busy = false;
      renderRun();
      schedule(0);
    }
  }

  async function download(name, folder = "checkpoints") {
    const run = state.run;
    if (!run) return;
    try {
      const response = await api("GET", runPath(run.id, folder, encodeURIComponent(name)));
      const url = URL.createObjectURL(await response.blob());
      const link = el("a", { href: url, download: `${run.id}-${name}` });
      document.body.append(link);
      link.click();
      link.remove();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    } catch (err) {
      showError(`Download of ${name} failed`, err);
    }
  }

  // -- server-sent events --------------------------------------------------------------------------
  function disconnectEvents() {
    if (state.events) state.events.abort();
    state.events = null;
    state.eventsRun = null;
    state.live = false;
  }

  // Events arrive in bursts (one per episode); refresh at most once a second because of them.
  function soon() {
    if (state.soon) return;
    state.soon = setTimeout(() => {
      state.soon = 0;
      schedule(0);
    }, 1000);
  }

  function handleEventBlock(block) {
    let name = "message";
    const data = [];
    for (const line of block.split("\n")) {
      if (!line || line.startsWith(":")) continue;
      const i = line.indexOf(":");
      const field = i < 0 ? line : line.slice(0, i);
      const value = i < 0 ? "" : line.slice(i + 1).replace(/^ /, "");
      if (field === "event") name = value;
      else if (field === "data") data.push(value);
      else if (field === "id") state.lastEventId = value;
    }
    if (!data.length) return;
    let payload = data.join("\n");
    try { payload = JSON.parse(payload); } catch (_) { /* plain text */ }
    addEvent(name, payload);
    if (name === "episode") state.metricsStamp = "";
    soon();
  }

  async function connectEvents(id) {
    if (state.eventsRun === id) return;
    disconnectEvents();
    const controller = new AbortController();
    state.events = controller;
    state.eventsRun = id;
    state.lastEventId = null;
    let backoff = 1000;
    while (!controller.signal.aborted) {
      try {
        const headers = { Accept: "text/event-stream", Authorization: `Bearer ${state.token}` };
        if (state.lastEventId) headers["Last-Event-ID"] = state.lastEventId; // replay what was missed
        const response = await fetch(`${API}${runPath(id, "events")}`, {
          headers,
          cache: "no-store",
          signal: controller.signal,
        });
        if (!response.ok) throw await errorOf(response, "GET", runPath(id, "events"));
        state.live = true;
        setConnection("live", "live");
        backoff = 1000;
        const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
        let buffer = "";
        for (;;) {
          const { value, done } = await reader.read();
          if (done) break;
          buffer = (buffer + value).replace(/\r\n?/g, "\n");
          let end;
          while ((end = buffer.indexOf("\n\n")) >= 0) {
            handleEventBlock(buffer.slice(0, end));
            buffer = buffer.slice(end + 2);
          }
        }
      } catch (err) {
        if (controller.signal.aborted) return;
        if (err.status === 401 || err.status === 403 || err.status === 404) {
          state.live = false;
          return; // polling shows the problem
        }
      }
      state.live = false;
      if (controller.signal.aborted) return;
      setConnection("ok", "connected (polling)");
      await new Promise((resolve) => setTimeout(resolve, backoff));
      backoff = Math.min(backoff * 2, 15000);
    }
  }

  // -- start ---------------------------------------------------------------------------------------
  function init() {
    charts.return = new SteadyCharts.LineChart($("chart-return"), { emptyText: "no episodes yet" });
    charts.continuity = new SteadyCharts.LineChart($("chart-continuity"), { emptyText: "no episodes yet" });
    charts.intervention = new SteadyCharts.LineChart($("chart-intervention"), { emptyText: "no episodes yet" });
    $("token-input").value = state.token;
    $("token-form").addEventListener("submit", (event) => {
      event.preventDefault();
      state.token = $("token-input").value.trim();
      if (state.token) localStorage.setItem(TOKEN_KEY, state.token);
      else localStorage.removeItem(TOKEN_KEY);
      clearError();
      disconnectEvents();
      state.run = null;
      schedule(0);
    });
    $("token-forget").addEventListener("click", () => {
      localStorage.removeItem(TOKEN_KEY);
      state.token = "";
      $("token-input").value = "";
      disconnectEvents();
      state.runs = [];
      renderRuns();
      select(null);
      setConnection("idle", "no token");
    });
    $("error-close").addEventListener("click", clearError);
    document.addEventListener("visibilitychange", () => {
      if (!document.hidden && state.token) schedule(0);
    });
    $("state-filter").addEventListener("change", () => schedule(0));
    for (const button of document.querySelectorAll("#controls button")) {
      button.addEventListener("click", () => act(button.dataset.action));
    }
    renderCharts({});
    if (!state.token) {
      setConnection("idle", "no token");
      $("token-input").focus();
    }
    schedule(0);
  }

  init();
})();
