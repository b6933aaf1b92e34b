// The search tree as a thing to explore (in the spirit of D3Trees): a collapsible list whose children are fetched
// from the server when a node is opened (GET /api/episodes/{id}/history/{k}/tree?node=N), so a 2000-node tree never
// ships whole. Selecting a node shows its depth, action, visits, mean value and reward, and the cars at that node
// are drawn on the scene (Inspector.nodeCars).
import { $, fmt } from "./dom.js";
import { api } from "./api.js";

export const TreeExplorer = {
  episode: null,
  step: null,
  onSelect: null, // callback(nodeDetail | null)

  // Show the tree of step k of an episode (its root, collapsed), or say why there is none.
  async show(episode, step, hasTree) {
    this.episode = episode;
    this.step = step;
    const box = $("#tree-browser");
    $("#tree-detail").textContent = "";
    $("#tree-detail").dataset.node = "";
    if (step === 0 || !hasTree) {
      box.innerHTML = `<p class="muted">${step === 0 ? "no decision yet at step 0"
        : "the tree of this step is no longer kept (only the latest steps keep theirs)"}</p>`;
      return;
    }
    try {
      const out = await api("GET", `/api/episodes/${episode}/history/${step}/tree?node=0`);
      if (episode !== this.episode || step !== this.step) return;
      if (!out.node) { box.innerHTML = '<p class="muted">this planner does not search (no tree)</p>'; return; }
      box.innerHTML = "";
      const ul = document.createElement("ul");
      ul.className = "tree";
      ul.appendChild(this.item(out.node));
      box.appendChild(ul);
      $("#tree-count").textContent = `${out.n_nodes} nodes`;
    } catch (err) {
      box.innerHTML = `<p class="form-error">${err.message}</p>`;
    }
  },

  label(n) {
    const what = n.kind === "action" ? `<b>${n.action_name}</b>` : (n.depth === 0 ? "<b>root</b>" : "state");
    return `${what} · d ${n.depth} · N ${n.visits} · Q ${fmt(n.value, 3)}` +
      (n.kind === "state" && n.depth > 0 ? ` · r ${fmt(n.reward, 2)}` : "");
  },

  item(n) {
    const li = document.createElement("li");
    li.dataset.node = String(n.id);
    const toggle = document.createElement("span");
    toggle.className = "toggle";
    toggle.textContent = n.n_children ? "▸" : "·";
    const text = document.createElement("span");
    text.className = `node ${n.kind}`;
    text.innerHTML = this.label(n) + (n.n_children ? ` <span class="muted">(${n.n_children})</span>` : "");
    li.append(toggle, text);
    toggle.addEventListener("click", () => this.toggle(li, n));
    text.addEventListener("click", () => this.select(n.id));
    return li;
  },

  async toggle(li, n) {
    const open = li.querySelector(":scope > ul");
    if (open) { open.remove(); li.firstChild.textContent = "▸"; return; }
    if (!n.n_children) return;
    const out = await api("GET", `/api/episodes/${this.episode}/history/${this.step}/tree?node=${n.id}`);
    const ul = document.createElement("ul");
    for (const ch of out.children) ul.appendChild(this.item(ch));
    li.appendChild(ul);
    li.firstChild.textContent = "▾";
  },

  // Select a node picked on the scene: the root opens first when the node is one of its children and not listed
  // yet (the scene shows the root's children by default), so the node is highlighted in the list.
  async reveal(nodeId) {
    const root = document.querySelector('#tree-browser li[data-node="0"]');
    if (root && !document.querySelector(`#tree-browser li[data-node="${nodeId}"]`) && !root.querySelector(":scope > ul")) {
      const out = await api("GET", `/api/episodes/${this.episode}/history/${this.step}/tree?node=0`);
      if (out.node) await this.toggle(root, out.node);
    }
    return this.select(nodeId);
  },

  // Select a node (from the list or a value circle on the scene): its detail and the cars at it.
  async select(nodeId) {
    const out = await api("GET", `/api/episodes/${this.episode}/history/${this.step}/tree?node=${nodeId}`);
    const n = out.node;
    for (const el of document.querySelectorAll("#tree-browser .selected")) el.classList.remove("selected");
    const li = document.querySelector(`#tree-browser li[data-node="${nodeId}"] > .node`);
    if (li) li.classList.add("selected");
    const d = $("#tree-detail");
    d.innerHTML = `<b>node ${n.id}</b> (${n.kind}) · depth ${n.depth} · action ${n.action_name ?? "–"} · ` +
      `visits ${n.visits} · mean value ${fmt(n.value, 3)} · reward ${fmt(n.reward, 2)}` +
      (n.cars.length ? ` · cars at this node: ${n.cars.map((c) => `${c.label} ${fmt(c.v, 1)} m/s`).join(", ")}` : "");
    d.dataset.node = String(n.id);
    if (this.onSelect) this.onSelect(n);
  },
};
