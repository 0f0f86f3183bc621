//! How far two instructors agree when both rate an attempt (`docs/review.md`): over the attempts
//! with two or more ratings, the first two by time are the pair. Of their global ratings: exact
//! agreement, agreement within one point and Cohen's kappa with quadratic weights; of each
//! checklist item: percent agreement. Pure arithmetic on ratings; no store, no HTTP.

use std::collections::BTreeMap;

use tuohy_protocol::api::{Agreement, ItemAgreement, Rating};

/// The global rating's categories, 1 to 5.
const CATEGORIES: usize = 5;

/// The agreement of `cohort`'s instructors over its ratings, by session (each session's first
/// saved first, as [`crate::store::SessionStore::cohort_ratings`] gives them).
pub fn agreement(cohort: &str, ratings: &BTreeMap<i64, Vec<Rating>>) -> Agreement {
    let pairs: Vec<(&Rating, &Rating)> = ratings
        .values()
        .filter_map(|r| match r.as_slice() {
            [a, b, ..] => Some((a, b)),
            _ => None,
        })
        .collect();
    let n = pairs.len();
    let fraction = |count: usize, of: usize| (of > 0).then(|| count as f64 / of as f64);
    let globals: Vec<(u8, u8)> = pairs.iter().map(|(a, b)| (a.global, b.global)).collect();
    let exact = globals.iter().filter(|(a, b)| a == b).count();
    let within_one = globals.iter().filter(|(a, b)| a.abs_diff(*b) <= 1).count();

    // Items in the order they first appear, each with (pairs marking it, pairs agreeing).
    let mut order: Vec<&str> = Vec::new();
    let mut counts: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    for (a, b) in &pairs {
        for mark in &a.checklist {
            let Some(other) = b.checklist.iter().find(|m| m.item == mark.item) else {
                continue;
            };
            let entry = counts.entry(mark.item.as_str()).or_insert_with(|| {
                order.push(mark.item.as_str());
                (0, 0)
            });
            entry.0 += 1;
            entry.1 += usize::from(mark.done == other.done);
        }
    }
    let items = order
        .into_iter()
        .map(|item| {
            let (n, agree) = counts[item];
            ItemAgreement {
                item: item.to_owned(),
                n,
                agreement: fraction(agree, n),
            }
        })
        .collect();
    Agreement {
        cohort: cohort.to_owned(),
        n,
        exact: fraction(exact, n),
        within_one: fraction(within_one, n),
        kappa_quadratic: quadratic_kappa(&globals),
        items,
    }
}

/// Cohen's weighted kappa with quadratic weights (Cohen 1968) of paired ratings 1 to 5:
/// 1 - sum(w * observed) / sum(w * expected), with the disagreement weight
/// w(i, j) = (i - j)^2 / (k - 1)^2, the observed proportions of each pair of categories and the
/// expected ones the product of the two raters' marginal proportions. None without pairs, or
/// when the expected disagreement is zero (both raters used one and the same category), where
/// it is undefined.
pub fn quadratic_kappa(pairs: &[(u8, u8)]) -> Option<f64> {
    if pairs.is_empty() {
        return None;
    }
    let n = pairs.len() as f64;
    let index = |r: u8| usize::from(r.clamp(1, CATEGORIES as u8) - 1);
    let mut observed = [[0.0; CATEGORIES]; CATEGORIES];
    let (mut first, mut second) = ([0.0; CATEGORIES], [0.0; CATEGORIES]);
    for &(a, b) in pairs {
        observed[index(a)][index(b)] += 1.0 / n;
        first[index(a)] += 1.0 / n;
        second[index(b)] += 1.0 / n;
    }
    let (mut o, mut e) = (0.0, 0.0);
    let span = ((CATEGORIES - 1) * (CATEGORIES - 1)) as f64;
    for i in 0..CATEGORIES {
        for j in 0..CATEGORIES {
            let w = (i.abs_diff(j) * i.abs_diff(j)) as f64 / span;
            o += w * observed[i][j];
            e += w * first[i] * second[j];
        }
    }
    (e > 0.0).then(|| 1.0 - o / e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tuohy_protocol::api::ChecklistMark;

    fn rating(session_id: i64, instructor_id: i64, global: u8, done: &[(&str, bool)]) -> Rating {
        Rating {
            session_id,
            instructor_id,
            instructor: format!("i{instructor_id}"),
            checklist: done
                .iter()
                .map(|(item, done)| ChecklistMark {
                    item: (*item).into(),
                    done: *done,
                })
                .collect(),
            global,
            comment: String::new(),
            created_at_s: instructor_id as f64,
            updated_at_s: instructor_id as f64,
        }
    }

    #[test]
    fn the_quadratic_kappa_matches_a_hand_computed_table_and_its_limits() {
        // Four attempts rated (1, 1), (2, 3), (4, 4), (5, 3). Observed weighted disagreement:
        // (0 + 1 + 0 + 4) / 16 / 4 = 0.078125. Marginals: the first rater's {1, 2, 4, 5} a
        // quarter each, the second's {1: 1/4, 3: 1/2, 4: 1/4}; the expected weighted
        // disagreement, the sum over i, j of p_i q_j (i - j)^2 / 16, is 0.234375 (summed here
        // as a check), so kappa = 1 - 0.078125 / 0.234375 = 2/3. Independently, the quadratic
        // kappa is 2 cov(a, b) / (var a + var b + (mean a - mean b)^2) with population moments
        // (Fleiss and Cohen 1973): 2 * 1.25 / (2.5 + 1.1875 + 0.0625) = 2/3.
        let pairs = [(1, 1), (2, 3), (4, 4), (5, 3)];
        let first = [0.25, 0.25, 0.0, 0.25, 0.25];
        let second = [0.25, 0.0, 0.5, 0.25, 0.0];
        let mut e = 0.0;
        for i in 0..5_i32 {
            for j in 0..5_i32 {
                e += first[i as usize] * second[j as usize] * f64::from((i - j).pow(2)) / 16.0;
            }
        }
        assert!((e - 0.234375).abs() < 1e-12, "{e}");
        let kappa = quadratic_kappa(&pairs).unwrap();
        assert!((kappa - 2.0 / 3.0).abs() < 1e-12, "{kappa}");
        // Perfect agreement is 1; no pairs, or one category only, have none.
        assert_eq!(quadratic_kappa(&[(1, 1), (3, 3), (5, 5)]), Some(1.0));
        assert_eq!(quadratic_kappa(&[]), None);
        assert_eq!(quadratic_kappa(&[(4, 4), (4, 4)]), None);
        // Complete reversal of two categories at the ends is -1.
        assert_eq!(quadratic_kappa(&[(1, 5), (5, 1)]), Some(-1.0));
    }

    #[test]
    fn the_first_two_ratings_of_each_attempt_make_its_pair() {
        let mut by_session = BTreeMap::new();
        by_session.insert(
            1,
            vec![
                rating(1, 1, 3, &[("a", true), ("b", true)]),
                rating(1, 2, 3, &[("a", true), ("b", false)]),
                rating(1, 3, 1, &[("a", false), ("b", false)]), // a third: not counted
            ],
        );
        by_session.insert(
            2,
            vec![
                rating(2, 1, 2, &[("a", true), ("b", true)]),
                rating(2, 2, 4, &[("b", true), ("c", true)]),
            ],
        );
        by_session.insert(3, vec![rating(3, 1, 5, &[("a", true)])]); // one rating: no pair
        let a = agreement("Year 1", &by_session);
        assert_eq!(a.n, 2);
        assert_eq!(a.exact, Some(0.5));
        assert_eq!(a.within_one, Some(0.5));
        let items: Vec<(&str, usize, Option<f64>)> = a
            .items
            .iter()
            .map(|i| (i.item.as_str(), i.n, i.agreement))
            .collect();
        // `c` is in one rating of a pair only: no pair marks it on both sides.
        assert_eq!(items, [("a", 1, Some(1.0)), ("b", 2, Some(0.5))]);
        let none = agreement("Year 2", &BTreeMap::new());
        assert_eq!(
            (none.n, none.exact, none.kappa_quadratic, none.items.len()),
            (0, None, None, 0)
        );
    }
}
