"use strict";
(function () {
  const data = JSON.parse(document.getElementById("run-data").textContent);
  const slider = document.getElementById("time-slider");
  const play = document.getElementById("play");
  const label = document.getElementById("time-label");
  const robot = document.getElementById("robot");
  const layer = document.getElementById("anim-backups");
  const chips = Array.from(document.querySelectorAll("#active-parts .chip"));
  const none = document.getElementById("no-active");
  const NS = "http://www.w3.org/2000/svg";
  const last = data.times.length - 1;

  function show(k) {
    k = Math.max(0, Math.min(last, k | 0));
    const p = data.robot[k];
    robot.setAttribute("cx", p[0]);
    robot.setAttribute("cy", p[1]);
    label.textContent = "t = " + data.times[k].toFixed(3) + " s";
    while (layer.firstChild) layer.removeChild(layer.firstChild);
    for (const b of data.backups[k] || []) {
      const pts = [];
      for (let i = 0; i + 1 < b.points.length; i += 2) pts.push(b.points[i] + "," + b.points[i + 1]);
      const halo = document.createElementNS(NS, "polyline");
      halo.setAttribute("points", pts.join(" "));
      halo.setAttribute("fill", "none");
      halo.setAttribute("stroke", "#fff");
      halo.setAttribute("stroke-width", "7");
      halo.setAttribute("stroke-linejoin", "round");
      layer.appendChild(halo);
      const line = document.createElementNS(NS, "polyline");
      line.setAttribute("points", pts.join(" "));
      line.setAttribute("fill", "none");
      line.setAttribute("stroke", b.color);
      line.setAttribute("stroke-width", "3.5");
      line.setAttribute("stroke-linejoin", "round");
      line.setAttribute("stroke-dasharray", b.part === null ? "6 4" : "none");
      line.setAttribute("class", "anim-backup");
      line.setAttribute("data-part", b.part === null ? "brake" : String(b.part));
      layer.appendChild(line);
      const n = b.points.length;
      if (n >= 2) {
        const end = document.createElementNS(NS, "circle");
        end.setAttribute("cx", b.points[n - 2]);
        end.setAttribute("cy", b.points[n - 1]);
        end.setAttribute("r", "5");
        end.setAttribute("fill", b.color);
        end.setAttribute("stroke", "#111");
        end.setAttribute("stroke-width", "1.5");
        layer.appendChild(end);
      }
    }
    const active = new Set(data.active[k] || []);
    for (const c of chips) c.classList.toggle("on", active.has(Number(c.dataset.part)));
    none.style.display = active.size ? "none" : "inline";
  }

  let playing = false, startWall = 0, startTime = 0;
  function frame(now) {
    if (!playing) return;
    const t = startTime + (now - startWall) / 1000;
    let k = Number(slider.value);
    while (k < last && data.times[k + 1] <= t) k++;
    slider.value = String(k);
    show(k);
    if (k >= last) { stop(); return; }
    requestAnimationFrame(frame);
  }
  function stop() { playing = false; play.textContent = "Play"; }
  play.addEventListener("click", function () {
    if (playing) { stop(); return; }
    if (Number(slider.value) >= last) slider.value = "0";
    playing = true;
    play.textContent = "Pause";
    startWall = performance.now();
    startTime = data.times[Number(slider.value)];
    requestAnimationFrame(frame);
  });
  slider.addEventListener("input", function () { stop(); show(Number(slider.value)); });
  show(0);
})();
