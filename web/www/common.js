// Shared by the two pages: start the wasm module and fetch assets as bytes.
import init, { Engine } from "./pkg/latentact_web.js";

export async function startEngine() {
  await init();
  if (!navigator.gpu) throw new Error("this browser has no WebGPU (navigator.gpu is undefined)");
  return await Engine.start();
}

// The adapter as the engine names it, or as the browser describes it (a
// browser may leave wgpu's adapter name empty).
export async function adapterName(engine) {
  const name = engine.adapter();
  if (name) return name;
  const info = (await navigator.gpu.requestAdapter())?.info ?? {};
  return [info.vendor, info.architecture, info.description].filter(Boolean).join(" ") || "unnamed";
}

export async function bytes(path) {
  const r = await fetch(path);
  if (!r.ok) throw new Error(`fetching ${path}: HTTP ${r.status}`);
  return new Uint8Array(await r.arrayBuffer());
}

export async function json(path) {
  return JSON.parse(new TextDecoder().decode(await bytes(path)));
}

// The result a test driver reads back (window.latentactResult), also shown on the page.
export function report(result) {
  window.latentactResult = result;
  const el = document.getElementById("status");
  el.textContent = result.ok ? "ok" : "FAILED" + (result.error ? ": " + result.error : "");
  el.className = result.ok ? "ok" : "bad";
}
