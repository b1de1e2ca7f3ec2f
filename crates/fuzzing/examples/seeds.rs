//! Writes the seed corpora into `fuzz/corpus/` (see `fuzzing::seeds`).

fn main() -> std::io::Result<()> {
    let root = fuzzing::seeds::repo_root();
    let n = fuzzing::seeds::write(&root)?;
    println!(
        "{n} seeds written under {}",
        root.join("fuzz/corpus").display()
    );
    Ok(())
}
