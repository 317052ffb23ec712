//! Writes the outputs of the synthetic run into a directory, to look at the report:
//! `cargo run -p latency-tools --example synthetic_report -- out/synthetic [SECONDS]`.

fn main() {
    let dir = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "out/synthetic".into());
    let (meta, records) = latency_tools::synthetic::synthetic_run(
        std::env::args()
            .nth(2)
            .and_then(|s| s.parse().ok())
            .unwrap_or(20.0),
    );
    match latency_tools::write_run(std::path::Path::new(&dir), &meta, &records) {
        Ok(summary) => println!("wrote {} files into {dir}", summary.files.len()),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
