//! Pure helpers of the review pages: the sign-in's `next`, and the CUSUM learning curve's constants (Kestin 1995; Bolsin and Colson 2000), as docs/review.md
//! defines them; the server computes the curve, the page draws its limits (and checks them).

export interface CusumParams {
  p0: number;
  p1: number;
  alpha: number;
  beta: number;
}

/** s (the step a success takes down; a failure goes up by 1 - s), and the limits h0 and h1. */
export function cusumLimits(c: CusumParams): { s: number; h0: number; h1: number } {
  const P = Math.log(c.p1 / c.p0);
  const Q = Math.log((1 - c.p0) / (1 - c.p1));
  const a = Math.log((1 - c.beta) / c.alpha);
  const b = Math.log((1 - c.alpha) / c.beta);
  return { s: Q / (P + Q), h0: b / (P + Q), h1: a / (P + Q) };
}

/** The curve from the outcomes (true: success): what the server sends as `values`. */
export function cusumValues(successes: readonly boolean[], c: CusumParams): number[] {
  const { s } = cusumLimits(c);
  let sum = 0;
  return successes.map((ok) => (sum += ok ? -s : 1 - s));
}

/** Only a path on this site: a `next` elsewhere would make the sign-in an open redirect. */
export function safeNext(next: string | null): string {
  return next && next.startsWith("/") && !next.startsWith("//") && !next.startsWith("/\\") ? next : "/review";
}
