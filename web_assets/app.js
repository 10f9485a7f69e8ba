// Shows the server's capacity next to the navigation; the game itself runs in the iframe.
"use strict";

async function refreshStatus() {
  const el = document.getElementById("server-status");
  try {
    const r = await fetch("/api/health", { cache: "no-store" });
    const h = await r.json();
    if (h.status !== "ok") {
      el.textContent = "server starting…";
      return;
    }
    el.textContent = `${h.sessions} of ${h.max_sessions} games in progress · models: ${h.dataset}`;
    el.dataset.sessions = h.sessions;
  } catch (err) {
    el.textContent = "server unreachable";
  }
}

refreshStatus();
setInterval(refreshStatus, 5000);
