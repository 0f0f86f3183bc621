//! Fixed-size rings of numbers for the plots: allocated once, pushed into every frame, read out
//! in order without garbage.

export class Ring {
  private readonly cols: Float64Array[];
  private head = 0;
  private len = 0;
  /** Bumped by every push and clear: readers redraw when it changed, not only the length. */
  version = 0;

  constructor(
    readonly capacity: number,
    readonly width: number,
  ) {
    this.cols = Array.from({ length: width }, () => new Float64Array(capacity));
  }

  get length(): number {
    return this.len;
  }

  clear(): void {
    this.version++;
    this.head = 0;
    this.len = 0;
  }

  push(...values: number[]): void {
    this.version++;
    for (let c = 0; c < this.width; c++) this.cols[c]![this.head] = values[c] ?? Number.NaN;
    this.head = (this.head + 1) % this.capacity;
    if (this.len < this.capacity) this.len++;
  }

  /** The i-th oldest value of column c. */
  at(i: number, c: number): number {
    const start = (this.head - this.len + this.capacity) % this.capacity;
    return this.cols[c]![(start + i) % this.capacity]!;
  }

  last(c: number): number {
    return this.len ? this.at(this.len - 1, c) : Number.NaN;
  }

  /** Copies the columns out in order into `out` (reused arrays of at least `length`). */
  columns(out: number[][]): number[][] {
    for (let c = 0; c < this.width; c++) {
      const o = out[c] ?? (out[c] = []);
      o.length = this.len;
      for (let i = 0; i < this.len; i++) o[i] = this.at(i, c);
    }
    return out;
  }
}
