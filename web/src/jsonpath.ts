// Locates a validation error's JSON path (`uncertain[0].distribution.std`) in the editor's text.

export interface Span {
  start: number;
  end: number;
}

/** Maps every path in a JSON document to the span of its member (key and value) or element. */
export function locate(text: string): Map<string, Span> {
  const spans = new Map<string, Span>();
  let i = 0;
  const ws = () => {
    while (i < text.length && /\s/.test(text[i])) i++;
  };
  const str = () => {
    const s = i;
    i++;
    while (i < text.length && text[i] !== '"') i += text[i] === '\\' ? 2 : 1;
    i++;
    return JSON.parse(text.slice(s, i)) as string;
  };
  const value = (path: string, start: number): void => {
    ws();
    const c = text[i];
    if (c === '{') {
      i++;
      ws();
      while (i < text.length && text[i] !== '}') {
        ws();
        const ks = i;
        const key = str();
        ws();
        i++; // ':'
        const p = path ? `${path}.${key}` : key;
        value(p, ks);
        ws();
        if (text[i] === ',') i++;
        ws();
      }
      i++;
    } else if (c === '[') {
      i++;
      ws();
      let n = 0;
      while (i < text.length && text[i] !== ']') {
        ws();
        value(`${path}[${n++}]`, i);
        ws();
        if (text[i] === ',') i++;
        ws();
      }
      i++;
    } else if (c === '"') {
      str();
    } else {
      while (i < text.length && !/[\s,\]}]/.test(text[i])) i++;
    }
    spans.set(path, { start, end: i });
  };
  try {
    ws();
    value('', i);
  } catch {
    /* a partial map is still useful */
  }
  return spans;
}

/** The span of `path`, or of its nearest ancestor that is in the text. */
export function find(spans: Map<string, Span>, path: string): Span | undefined {
  let p = path;
  for (;;) {
    const s = spans.get(p);
    if (s) return s;
    if (!p) return undefined;
    const cut = Math.max(p.lastIndexOf('.'), p.lastIndexOf('['));
    p = cut > 0 ? p.slice(0, cut) : '';
  }
}

/** 1-based line of an offset. */
export function lineOf(text: string, offset: number): number {
  let line = 1;
  for (let k = 0; k < offset && k < text.length; k++) if (text.charCodeAt(k) === 10) line++;
  return line;
}

/** Line and column of a `JSON.parse` failure, when the engine reports a position. */
export function parseErrorAt(text: string, err: unknown): { line: number; col: number } | null {
  const m = /position (\d+)/.exec(String(err));
  if (m) {
    const pos = Number(m[1]);
    const line = lineOf(text, pos);
    return { line, col: pos - text.lastIndexOf('\n', pos - 1) };
  }
  const lc = /line (\d+) column (\d+)/.exec(String(err));
  return lc ? { line: Number(lc[1]), col: Number(lc[2]) } : null;
}
