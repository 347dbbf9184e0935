//! `refpose link`: the web app's address that reruns a reproduction bundle from where it is published,
//! and checks that it gives the recorded result.

use super::CliResult;
use clap::Args;
use refpose::bundle::Bundle;
use refpose::capture::decode;
use refpose::link::{LinkDevice, LinkInputs, LinkState};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub(crate) struct LinkArgs {
    /// The bundle (`estimate --bundle-out`, or the web app's download).
    bundle: PathBuf,
    /// Where the bundle will be published: an https address (or one on the web app's own server).
    #[arg(long)]
    url: String,
    /// The web app's address.
    #[arg(long, default_value = "http://127.0.0.1:8080/")]
    page: String,
}

pub(crate) fn run(a: LinkArgs) -> CliResult {
    let name = a.bundle.display().to_string();
    let bytes = decode::read_file(&a.bundle)?;
    let size = bytes.len() as u64;
    let bundle = Bundle::from_zip(bytes, &name)?;
    let state = LinkState {
        device: LinkDevice::Auto,
        inputs: LinkInputs::Bundle {
            url: a.url,
            bytes: size,
        },
        expect: Some(bundle.expected()),
    };
    // The page's own address may serve the bundle too.
    let origin = a.page.split('/').take(3).collect::<Vec<_>>().join("/");
    let hash = state.encode()?;
    LinkState::decode(&hash, &origin)?;
    println!("{}#{hash}", a.page.split('#').next().unwrap_or_default());
    Ok(())
}
