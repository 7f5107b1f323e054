// The API token of `gearuq serve --auth token` (docs/API.md, "Who may do what"): kept in this tab's
// sessionStorage (gone when the tab closes, never in a URL), sent as `Authorization: Bearer`, and the event
// stream read with fetch, since EventSource cannot send a header.

const KEY = 'gearuq.token';

export function getToken(): string {
  try {
    return sessionStorage.getItem(KEY) ?? '';
  } catch {
    return '';
  }
}

export function setToken(token: string) {
  try {
    if (token) sessionStorage.setItem(KEY, token);
    else sessionStorage.removeItem(KEY);
  } catch {
    /* storage disabled: the token lasts for this page only */
  }
}

/** The request headers that carry the token, if one is set. */
export function authHeaders(): Record<string, string> {
  const token = getToken();
  return token ? { Authorization: `Bearer ${token}` } : {};
}

type AuthListener = (status: 401 | 403, detail: string) => void;
let listener: AuthListener = () => undefined;

/** Who hears of a 401 or 403 (the page shows a message). */
export function onAuthProblem(f: AuthListener) {
  listener = f;
}

export function reportAuthProblem(status: number, detail: string) {
  if (status === 401 || status === 403) listener(status, detail);
}

/** One server-sent event. */
export interface StreamEvent {
  type: string;
  data: string;
}

/**
 * An event stream read with fetch (so the token goes in a header), with EventSource's parsing: `event:`,
 * `data:` (joined by newlines), a blank line dispatches; comments are skipped. It reconnects after a second when
 * the stream ends or fails, until closed; a 401 or 403 stops it and is reported.
 */
export class AuthEventSource {
  private readonly controller = new AbortController();
  private readonly listeners = new Map<string, ((ev: StreamEvent) => void)[]>();
  private closed = false;
  onerror: (() => void) | null = null;

  constructor(private readonly url: string) {
    void this.run();
  }

  addEventListener(type: string, f: (ev: StreamEvent) => void) {
    this.listeners.set(type, [...(this.listeners.get(type) ?? []), f]);
  }

  close() {
    this.closed = true;
    this.controller.abort();
  }

  private dispatch(type: string, data: string) {
    for (const f of this.listeners.get(type || 'message') ?? []) f({ type: type || 'message', data });
  }

  private async run() {
    while (!this.closed) {
      try {
        const res = await fetch(this.url, { headers: { Accept: 'text/event-stream', ...authHeaders() }, signal: this.controller.signal });
        if (res.status === 401 || res.status === 403) {
          const doc = await res.json().catch(() => ({}));
          reportAuthProblem(res.status, (doc as { detail?: string }).detail ?? res.statusText);
          this.close();
          return;
        }
        if (!res.ok || !res.body) throw new Error(`HTTP ${res.status}`);
        await this.read(res.body);
      } catch {
        if (this.closed) return;
      }
      this.onerror?.();
      if (this.closed) return;
      await new Promise((r) => setTimeout(r, 1000));
    }
  }

  private async read(body: ReadableStream<Uint8Array>) {
    const reader = body.getReader();
    const decoder = new TextDecoder();
    let buffer = '';
    let type = '';
    let data: string[] = [];
    for (;;) {
      const { value, done } = await reader.read();
      if (done) return;
      buffer += decoder.decode(value, { stream: true });
      let nl: number;
      while ((nl = buffer.search(/\r\n|\r|\n/)) >= 0) {
        const line = buffer.slice(0, nl);
        buffer = buffer.slice(nl + (buffer.startsWith('\r\n', nl) ? 2 : 1));
        if (line === '') {
          if (data.length) this.dispatch(type, data.join('\n'));
          type = '';
          data = [];
          continue;
        }
        if (line.startsWith(':')) continue;
        const colon = line.indexOf(':');
        const field = colon < 0 ? line : line.slice(0, colon);
        const text = colon < 0 ? '' : line.slice(colon + 1).replace(/^ /, '');
        if (field === 'event') type = text;
        else if (field === 'data') data.push(text);
      }
    }
  }
}

/** Downloads `url` as `filename` with the token (a plain link cannot send the header). */
export async function download(url: string, filename: string) {
  const res = await fetch(url, { headers: authHeaders() });
  if (!res.ok) {
    const doc = await res.json().catch(() => ({}));
    reportAuthProblem(res.status, (doc as { detail?: string }).detail ?? res.statusText);
    return;
  }
  const href = URL.createObjectURL(await res.blob());
  const a = document.createElement('a');
  a.href = href;
  a.download = filename;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(href), 10_000);
}
