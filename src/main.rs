//! The `orchesis` binary: parses configuration and runs one mode.
mod bench;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("bench") {
        let suite = args.get(2).map(String::as_str).unwrap_or("");
        for record in bench::run_suite(suite, args.iter().any(|a| a == "--quick"))? {
            println!("{}", record.to_json());
        }
    }
    Ok(())
}
