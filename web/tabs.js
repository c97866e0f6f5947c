// Tabs for the side panels (Labels, Compare, Train, Evaluate, Export): buttons with
// data-tab="NAME" show the section with id "tab-NAME" and hide the others.

export function initTabs(root) {
  const buttons = [...root.querySelectorAll('[role="tab"][data-tab]')];
  const show = (name) => {
    for (const b of buttons) {
      const on = b.dataset.tab === name;
      b.setAttribute('aria-selected', String(on));
      b.tabIndex = on ? 0 : -1;
      const panel = root.querySelector(`#tab-${b.dataset.tab}`);
      if (panel) panel.hidden = !on;
    }
    root.dataset.tab = name;
  };
  for (const b of buttons) b.addEventListener('click', () => show(b.dataset.tab));
  show(buttons.length ? buttons[0].dataset.tab : '');
  return show;
}
