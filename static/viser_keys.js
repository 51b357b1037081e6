// Runs inside viser's client page (served at /viser/ by app/viser_page.py).
// Keys pressed in a control stay in that control: they are stopped on the <html> element, after
// the control has handled them (React listens on #root, below it) and before viser's keyboard
// camera and hotkeys (listening on document and window, above it). viser 1.1 itself skips only
// INPUT, TEXTAREA and SELECT, so the arrow keys that move a focused slider also turned the camera.
// - in a text field, slider, dropdown or list: every key stays there;
// - on a button, tab or checkbox: the camera's keys (arrows, W A S D Q E) stay there, the
//   explorer's hotkeys (P, L, C) still work after a click.
// Only keydown is stopped: a keyup always reaches viser, so a key held on the canvas is released.
"use strict";
(function () {
  const TYPING = "input, textarea, select, [contenteditable=''], [contenteditable=true], [role=slider], " +
    "[role=spinbutton], [role=combobox], [role=listbox], [role=option], [role=textbox]";
  const PRESSABLE = "button, a, [role=button], [role=tab], [role=checkbox], [role=switch], [role=radio], [role=menuitem]";
  const CAMERA_KEYS = new Set(["KeyW", "KeyA", "KeyS", "KeyD", "KeyQ", "KeyE",
    "ArrowUp", "ArrowDown", "ArrowLeft", "ArrowRight"]);
  function keep(event) {
    const el = event.target;
    if (!(el instanceof Element)) return false;
    if (el.closest(TYPING) !== null) return true;
    return CAMERA_KEYS.has(event.code) && el.closest(PRESSABLE) !== null;
  }
  for (const type of ["keydown", "keypress"]) {
    document.documentElement.addEventListener(type, (event) => {
      if (keep(event)) event.stopPropagation();
    });
  }
})();
