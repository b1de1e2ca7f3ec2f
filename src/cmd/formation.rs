use std::path::Path;

pub fn run(_input: &Path) -> anyhow::Result<()> {
    anyhow::bail!("formation: not built yet")
}
