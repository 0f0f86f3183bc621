//! A page that reloads on every change of its filters asks again before an earlier answer has
//! come; the server may answer the later question first. `latestOnly` lets each load draw only
//! while it is still the last one asked, so a slow answer to an earlier choice never replaces the
//! answer to the choice on screen.

/** A counter of loads: `begin()` starts one and gives a check that is true while no later one has begun. */
export function latestOnly(): () => () => boolean {
  let asked = 0;
  return () => {
    const mine = ++asked;
    return () => mine === asked;
  };
}
