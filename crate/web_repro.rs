//! The wasm-bindgen API of reproduction: a session's bundle and its result as a link states it, bundles
//! opened and rerun, and links read and written (the page has no parser of its own, so a link from a
//! stranger meets the same strict reading as in the native tests).

use crate::bundle::{backend_id, Agreement, Bundle, Expected};
use crate::link::{host, LinkState};
use crate::solve::QueryMask;
use crate::web::{js_error, Run, Session};
use std::cell::Ref;
use wasm_bindgen::prelude::*;

fn json(v: &impl serde::Serialize) -> Result<String, JsValue> {
    serde_json::to_string(v).map_err(js_error)
}

/// An agreement as the page shows it: its numbers and the rule it was held to.
fn agreement_json(a: Agreement) -> Result<String, JsValue> {
    let mut v = serde_json::to_value(a).map_err(js_error)?;
    v["rule"] = a.rule().into();
    Ok(v.to_string())
}

impl Session {
    fn run(&self) -> Result<Ref<'_, Run>, JsValue> {
        Ref::filter_map(self.last.borrow(), Option::as_ref)
            .map_err(|_| js_error("no estimate yet: run one first"))
    }
}

#[wasm_bindgen]
impl Session {
    /// The ZIP of the last estimate's reproduction bundle: the frames as used, the settings and the
    /// result; `model` names the feature model, recorded when the semantic maps were on.
    pub fn bundle(&self, model: String) -> Result<Vec<u8>, JsValue> {
        let run = self.run()?;
        let bundle = Bundle::new(
            &self.reference,
            &self.query,
            self.placement,
            self.mesh,
            &run.config,
            &run.backend,
            self.pair.semantic.as_ref().map(|s| (model, s.extractor)),
            run.result.clone(),
        );
        bundle.to_zip().map_err(js_error)
    }

    /// The last estimate's result as a link states it: the JSON of `{relative_rotation, loss, backend}`.
    pub fn expected(&self) -> Result<String, JsValue> {
        let run = self.run()?;
        json(&Expected::of(&run.result, &backend_id(&run.backend)))
    }

    /// How the last estimate compares with an expected result's JSON: `{rotation_deg, loss_change,
    /// same_backend, reproduced, rule}`.
    pub fn compare(&self, expected: &str) -> Result<String, JsValue> {
        let expected: Expected = serde_json::from_str(expected).map_err(js_error)?;
        let run = self.run()?;
        let new = Expected::of(&run.result, &backend_id(&run.backend));
        agreement_json(expected.compare(&new))
    }
}

/// A reproduction bundle opened in the tab.
#[wasm_bindgen]
pub struct ReproBundle(Bundle);

#[wasm_bindgen]
impl ReproBundle {
    /// Reads a bundle's ZIP (`name` names it in errors); every entry is checked against its manifest.
    #[wasm_bindgen(constructor)]
    pub fn new(bytes: Vec<u8>, name: &str) -> Result<ReproBundle, JsValue> {
        Bundle::from_zip(bytes, name)
            .map(ReproBundle)
            .map_err(js_error)
    }

    /// The JSON of its manifest: format, refpose version, backend, config, placement, mesh options,
    /// model, both frames' K and provenance, and the recorded result.
    pub fn manifest(&self) -> Result<String, JsValue> {
        json(&self.0.manifest)
    }

    /// The JSON of its configuration, for [`Session::estimate`].
    pub fn config(&self) -> Result<String, JsValue> {
        json(&self.0.manifest.config)
    }

    /// Its recorded result as a link states it.
    pub fn expected(&self) -> Result<String, JsValue> {
        json(&self.0.expected())
    }

    /// Whether its recorded result is the one a link states (the JSON of `{relative_rotation, loss,
    /// backend}`), number for number.
    pub fn records(&self, expected: &str) -> Result<bool, JsValue> {
        let expected: Expected = serde_json::from_str(expected).map_err(js_error)?;
        Ok(self.0.expected() == expected)
    }

    /// A session of its pair, prepared again from its frames.
    pub fn session(&self) -> Result<Session, JsValue> {
        let pair = self.0.pair().map_err(js_error)?;
        let (b, m) = (&self.0, &self.0.manifest);
        let prepared = (m.mesh, m.placement);
        // A bundle's configuration is the one its run used (its pick already decided), so the
        // query mask's origin changes nothing here.
        Ok(Session::of(
            pair,
            prepared,
            &b.reference,
            (&b.query, QueryMask::Given),
        ))
    }

    /// How `session`'s last estimate compares with the recorded result (as
    /// [`Session::compare`], with the hypotheses and the pose identical too on the same backend).
    pub fn compare(&self, session: &Session) -> Result<String, JsValue> {
        let run = session.run()?;
        agreement_json(self.0.compare(&run.result, &run.backend))
    }
}

/// Reads a link's hash for the page at `origin`: the JSON of `{state, host}`, `host` being the bundle
/// address's host (null for the sample), shown before anything is fetched.
#[wasm_bindgen(js_name = readLink)]
pub fn read_link(hash: &str, origin: &str) -> Result<String, JsValue> {
    let state = LinkState::decode(hash, origin).map_err(js_error)?;
    /// A file the link fetches, as the page shows it before asking.
    #[derive(serde::Serialize)]
    struct Fetch {
        what: &'static str,
        url: String,
        bytes: u64,
        host: String,
    }
    let fetches = state
        .fetches()
        .into_iter()
        .map(|(what, f)| {
            let host = host(&f.url, Some(origin)).map_err(js_error)?.to_owned();
            Ok(Fetch {
                what,
                url: f.url,
                bytes: f.bytes,
                host,
            })
        })
        .collect::<Result<Vec<_>, JsValue>>()?;
    // Serialized as a struct, not through a JSON value, so that the expected loss (an f32) reads back as
    // the number a bundle's record states, not its widening to f64.
    #[derive(serde::Serialize)]
    struct Read<'a> {
        state: &'a LinkState,
        fetches: Vec<Fetch>,
    }
    json(&Read {
        state: &state,
        fetches,
    })
}

/// The hash (without `#`) of a link state's JSON.
#[wasm_bindgen(js_name = makeLink)]
pub fn make_link(state: &str) -> Result<String, JsValue> {
    let state: LinkState = serde_json::from_str(state)
        .map_err(|e| js_error(format!("a link state the page wrote is malformed: {e}")))?;
    state.encode().map_err(js_error)
}
