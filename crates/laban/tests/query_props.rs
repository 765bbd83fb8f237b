//! Property tests of the query language: printing then parsing gives the same query, the JSON form
//! round-trips, and no input text makes the parser panic.

use laban::query::{self, Duration, Filter, FilterKey, Item, Query, Sign, TempoRange, Track};
use laban::{Direction, Level, Part, Rotation};
use proptest::prelude::*;

fn sign() -> impl Strategy<Value = Sign> {
    prop_oneof![
        (
            proptest::sample::select(Direction::ALL.to_vec()),
            proptest::sample::select(Level::ALL.to_vec())
        )
            .prop_map(|(dir, level)| Sign::Direction { dir, level }),
        Just(Sign::Hold),
        (
            prop_oneof![Just(Rotation::Right), Just(Rotation::Left)],
            1u32..=64
        )
            .prop_map(|(rotation, eighths)| Sign::Turn { rotation, eighths }),
        Just(Sign::Any),
    ]
}

fn duration() -> impl Strategy<Value = Duration> {
    prop_oneof![
        (1u32..=4000).prop_map(|k| Duration::Beats(f64::from(k) / 4.0)),
        (0.001f64..=1000.0).prop_map(Duration::Beats),
        (1u32..=600_000).prop_map(|k| Duration::Ms(f64::from(k))),
        (0.01f64..=600_000.0).prop_map(Duration::Ms),
    ]
}

fn items() -> impl Strategy<Value = Vec<Item>> {
    proptest::collection::vec(
        (sign(), duration()).prop_map(|(sign, duration)| Item { sign, duration }),
        1..6,
    )
}

fn query() -> impl Strategy<Value = Query> {
    let track_parts = proptest::sample::subsequence(Part::ALL.to_vec(), 1..=4);
    let filter = (
        proptest::sample::select(vec![
            FilterKey::Performer,
            FilterKey::Work,
            FilterKey::Tradition,
            FilterKey::DateFrom,
            FilterKey::DateTo,
        ]),
        "[ -~üé]{1,20}",
    )
        .prop_map(|(key, value)| Filter { key, value });
    (
        track_parts.prop_flat_map(|parts| {
            let n = parts.len();
            (Just(parts), proptest::collection::vec(items(), n..=n))
        }),
        any::<bool>(),
        proptest::option::of((0.25f64..=4.0, 0.25f64..=4.0)),
        proptest::option::of(0.0f64..=1.0),
        proptest::option::of(1u32..=1000),
        proptest::collection::vec(filter, 0..3),
    )
        .prop_map(|((parts, items), mirror, tempo, tol, top, filters)| Query {
            tracks: parts
                .into_iter()
                .zip(items)
                .map(|(part, items)| Track { part, items })
                .collect(),
            mirror,
            tempo: tempo.map(|(a, b)| TempoRange {
                min: a.min(b),
                max: a.max(b),
            }),
            tol,
            top,
            filters,
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn parse_of_print_is_the_query(q in query()) {
        let text = query::print(&q);
        let back = query::parse(&text);
        prop_assert_eq!(back.as_ref(), Ok(&q), "printed as {}", text);
    }

    #[test]
    fn json_round_trips(q in query()) {
        let json = serde_json::to_string(&q).unwrap();
        prop_assert_eq!(query::from_json(&json), Ok(q));
    }

    #[test]
    fn any_text_parses_or_fails_at_a_boundary(s in "\\PC{0,300}") {
        if let Err(e) = query::parse(&s) {
            prop_assert!(e.pos <= s.len());
            prop_assert!(s.is_char_boundary(e.pos));
        }
    }

    #[test]
    fn near_misses_never_panic(
        words in proptest::collection::vec(
            proptest::sample::select(vec![
                "right_arm", "support", ":", ",", ";", "forward", "l", "h", "hold", "turn",
                "right", "1/4", "0", "-1", "2.5", "ms", "_", "@top=", "@tempo=", "..", "@mirror",
                "@where", "performer=", "\"x", "\\", "1e9", "@tol=",
            ]),
            0..40,
        ),
        glue in proptest::collection::vec(prop_oneof![Just(""), Just(" ")], 40),
    ) {
        let s: String = words.iter().zip(&glue).map(|(w, g)| format!("{w}{g}")).collect();
        if let Err(e) = query::parse(&s) {
            prop_assert!(e.pos <= s.len());
        }
    }
}
