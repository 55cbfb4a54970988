/* Evaluated by tests/browser/shop_floor.py (page.evaluate): each is one arrow function. */
// LAYOUT
() => {
  const W = window.innerWidth, out = [];
  const de = document.documentElement;
  if (de.scrollWidth > W + 1) out.push(`page scrolls horizontally: ${de.scrollWidth} > ${W}`);
  const name = (el) => el.tagName.toLowerCase() + (el.id ? '#' + el.id : '') +
    (el.className && typeof el.className === 'string' ? '.' + el.className.trim().split(/\s+/).join('.') : '') +
    (el.textContent ? ' "' + el.textContent.trim().slice(0, 40) + '"' : '');
  for (const el of document.querySelectorAll('body *')) {
    if (el.closest('dialog:not([open])') || el.closest('[hidden]')) continue;
    const r = el.getBoundingClientRect();
    if (!r.width || !r.height) continue;
    const cs = getComputedStyle(el);
    if (cs.visibility === 'hidden' || cs.display === 'none') continue;
    if (r.right > W + 1 || r.left < -1) out.push(`${name(el)} spans x ${r.left.toFixed(0)}…${r.right.toFixed(0)}`);
    const clips = ['hidden', 'clip'].includes(cs.overflowX);
    if (clips && cs.textOverflow !== 'ellipsis' && el.scrollWidth > el.clientWidth + 2 && !el.closest('.viewer'))
      out.push(`${name(el)} cuts its content: ${el.scrollWidth} > ${el.clientWidth}`);
  }
  return out.slice(0, 12);
}
// NEXT
() => {
  const b = document.querySelector('[data-next-action]');
  if (!b) return 'no [data-next-action] button';
  const r = b.getBoundingClientRect();
  if (r.top < 0 || r.left < 0 || r.bottom > innerHeight || r.right > innerWidth)
    return `next button outside the viewport: ${JSON.stringify(r)}`;
  const hit = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
  if (!hit || !b.contains(hit)) return `next button covered by ${hit && hit.outerHTML.slice(0, 80)}`;
  return '';
}
