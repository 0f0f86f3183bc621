//! The review routes (docs/review.md): the boards, a trainee's page, the sessions and the player.
export function start(): void {}
