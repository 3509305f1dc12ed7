// Live job progress from the server-sent events of GET /api/jobs/{id}/events: an "job" event
// at each change, "end" once the job has finished (then the stream is closed, or the browser
// would reconnect). A browser holds at most six connections to a host over HTTP/1.1, so at
// most MAX_STREAMS jobs are watched at once; the rest of a list is refreshed by polling.
import type { Job, JobState } from "../api/types";

export const MAX_STREAMS = 3;
export const FINISHED: readonly JobState[] = ["succeeded", "failed", "cancelled"];

export interface JobWatch {
  job: (job: Job) => void;
  end: () => void;
}

export class JobStreams {
  private readonly sources = new Map<string, EventSource>();

  get count(): number {
    return this.sources.size;
  }

  watching(id: string): boolean {
    return this.sources.has(id);
  }

  /** Watch job ``id``; false when MAX_STREAMS are already open (unless ``force``). */
  watch(id: string, handlers: JobWatch, force = false): boolean {
    if (this.sources.has(id)) return true;
    if (!force && this.sources.size >= MAX_STREAMS) return false;
    const source = new EventSource(`/api/jobs/${encodeURIComponent(id)}/events`);
    source.addEventListener("job", (event) => handlers.job(JSON.parse((event as MessageEvent<string>).data) as Job));
    source.addEventListener("end", () => {
      this.close(id);
      handlers.end();
    });
    this.sources.set(id, source);
    return true;
  }

  close(id: string): void {
    this.sources.get(id)?.close();
    this.sources.delete(id);
  }

  closeAll(): void {
    for (const id of [...this.sources.keys()]) this.close(id);
  }
}
