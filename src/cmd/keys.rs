//! `swarm keys`: the credentials of a closed swarm for a scenario's agents.

use std::path::PathBuf;

use access::{CredentialsOptions, Swarm, write_credentials};
use anyhow::Context;
use scenario::Scenario;

#[derive(Debug, clap::Args)]
pub struct KeysArgs {
    /// The scenario whose agents and swarm id the credentials are for.
    #[arg(long)]
    pub scenario: PathBuf,
    /// The credentials directory to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Agents flown by a hardware gateway, comma separated (e.g. 0,1): each gets a
    /// `gateway-<id>` identity.
    #[arg(long, value_delimiter = ',')]
    pub gateways: Vec<u32>,
    /// A host name or IP address added to every certificate (repeatable), for other TLS
    /// clients; the peers themselves do not check names.
    #[arg(long)]
    pub san: Vec<String>,
    /// Replace the credentials already in the directory.
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: &KeysArgs) -> anyhow::Result<()> {
    let path = &args.scenario;
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let scenario = Scenario::from_toml_str(&text).with_context(|| format!("{}", path.display()))?;
    let swarm = Swarm::from_scenario(&scenario, &args.gateways)?;
    let written = write_credentials(
        &args.out,
        &swarm,
        &CredentialsOptions {
            extra_sans: args.san.clone(),
            force: args.force,
        },
    )?;
    let mut out = format!(
        "credentials of swarm {} ({}) in {}:\n",
        swarm.swarm_id,
        scenario.name,
        written.dir.display()
    );
    for file in &written.files {
        out.push_str(&format!("  {}\n", file.display()));
    }
    let names: Vec<String> = written.identities.iter().map(|i| i.to_string()).collect();
    out.push_str(&format!("identities: {}\n", names.join(", ")));
    out.push_str(&format!(
        "keep {} off the drones; each host needs ca.pem, roster.toml, acl.json5 and its own <identity>/",
        written.dir.join(access::layout::CA_KEY).display()
    ));
    super::print_stdout(&out)
}
