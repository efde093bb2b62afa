//! Molds stored by a version before the `mold_geometry` migration have no bounding box, area or
//! reoriented-triangle count in their row; `layup serve` reads their stored bytes once at start
//! and fills them in, so every mold the API lists carries them. A mold whose bytes no longer
//! read (a limit lowered since) keeps its nulls and is named in the log; nothing is deleted.

use tracing::{info, warn};

use crate::geometry::{LengthUnit, MeshFormat, MoldLimits, read_mold};
use crate::service::store::{MoldGeometry, Store, StoreError};

/// Fills in the geometry of every mold stored without it; returns how many were filled.
pub async fn backfill(store: &Store, limits: MoldLimits) -> Result<usize, StoreError> {
    let ids = store.molds_without_geometry().await?;
    let mut filled = 0;
    for id in &ids {
        let Some((format, unit, bytes)) = store.get_mold_bytes(id).await? else {
            continue; // deleted meanwhile
        };
        let (Some(format), Some(unit)) = (MeshFormat::parse(&format), LengthUnit::parse(&unit))
        else {
            warn!(mold = %id, "stored mold has format `{format}` / unit `{unit}`: geometry left empty");
            continue;
        };
        let limits = limits.clone();
        let read = tokio::task::spawn_blocking(move || {
            read_mold(&bytes, format, unit, &limits).map(|m| MoldGeometry::of(&m))
        })
        .await;
        match read {
            Ok(Ok(g)) => {
                store.set_mold_geometry(id, g).await?;
                filled += 1;
            }
            Ok(Err(e)) => {
                warn!(mold = %id, "stored mold no longer reads ({e}): geometry left empty")
            }
            Err(e) => warn!(mold = %id, "reading the stored mold stopped ({e})"),
        }
    }
    if filled > 0 {
        info!("filled in the geometry of {filled} mold(s) stored by an older version");
    }
    Ok(filled)
}
