//! `cli serve`: the HTTP + streaming server and the browser studio.

use anyhow::Result;

#[derive(clap::Args)]
pub struct ServeArgs {
    #[command(flatten)]
    config: server::Config,
}

pub fn run(a: ServeArgs) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(server::serve(a.config))?;
    Ok(())
}
