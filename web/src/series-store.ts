// The series of one job's result, per coordinate: a downsampled overview (drawn first) and the full series
// (fetched in the background; the error table and zoomed windows use it).

import { api, JobResult } from './api';

/** Points asked for the overview (the whole time span). */
export const OVERVIEW_POINTS = 1500;

export class SeriesStore {
  readonly overview = new Map<string, JobResult>();
  readonly full = new Map<string, JobResult>();
  private loading = new Map<string, Promise<void>>();

  /**
   * @param jobId the job
   * @param expectedPoints points of the full grid when the spec spells it out (else -1)
   * @param onFull called when a coordinate's full series has arrived
   */
  constructor(
    private readonly jobId: string,
    private readonly expectedPoints: number,
    private readonly onFull: (coord: string) => void,
  ) {}

  async loadOverview(coord: string): Promise<JobResult> {
    const have = this.overview.get(coord);
    if (have) return have;
    // `outputs=` is checked against the first solver's series, which a stability solver listed first does
    // not have: then ask for every series.
    const res = await api.result(this.jobId, [coord], OVERVIEW_POINTS).catch(() => api.result(this.jobId, [], OVERVIEW_POINTS));
    this.overview.set(coord, res);
    // A short run's overview is already the whole series.
    if (res.t.length <= OVERVIEW_POINTS * 1.05 && !this.full.has(coord) && res.t.length === this.expectedPoints) {
      this.full.set(coord, res);
    }
    return res;
  }

  ensureFull(coord: string): Promise<void> {
    if (this.full.has(coord)) return Promise.resolve();
    let p = this.loading.get(coord);
    if (!p) {
      p = api
        .result(this.jobId, [coord])
        .catch(() => api.result(this.jobId, []))
        .then((res) => {
          this.full.set(coord, res);
          this.onFull(coord);
        })
        .catch(() => {
          /* the overview still serves */
        })
        .finally(() => this.loading.delete(coord));
      this.loading.set(coord, p);
    }
    return p;
  }
}
