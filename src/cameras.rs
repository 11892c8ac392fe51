//! The real cameras of a cell file (`usb`, `folder`, `video`), opened for `labflow run` and
//! `labflow devices`: their frames at the size of the camera's calibration, read by the OpenCV
//! detection pipeline with that calibration. The cameras open in the vision worker
//! (`vision_worker.rs`); this process checks the calibration and holds the worker's handles.

use labflow_check::model::{Camera as LabCamera, Lab};
use labflow_drivers::cellfile::{CameraSource, CellFile, Driver};
use labflow_drivers::traits::{Camera, Vision};
use labflow_optics::CameraModel;
use std::path::Path;
use std::sync::Arc;

/// One camera, opened.
pub(crate) struct Opened {
    pub name: String,
    pub driver: &'static str,
    pub address: String,
    /// What it delivers, in words.
    pub state: String,
    pub camera: Arc<dyn Camera>,
    pub vision: Arc<dyn Vision>,
}

/// Opens every camera the cell file gives a real driver; each one that cannot be opened is
/// named with why. Calibration files are relative to `base`, the protocol file's folder.
pub(crate) async fn open_all(lab: &Lab, file: &CellFile, base: &Path) -> Result<Vec<Opened>, Vec<(String, String)>> {
    let mut opened = Vec::new();
    let mut failures = Vec::new();
    for device in &file.devices {
        let Driver::Camera(source) = &device.driver else { continue };
        let Some(camera) = lab.cameras.iter().find(|c| c.name == device.name) else { continue };
        match open(camera, source, base).await {
            Ok(o) => opened.push(o),
            Err(why) => failures.push((device.name.clone(), why)),
        }
    }
    if failures.is_empty() {
        Ok(opened)
    } else {
        Err(failures)
    }
}

/// The calibration a real camera's poses need: the lab's `intrinsics` file, which must exist,
/// and whose size must be the lab's `resolution` when it gives one.
fn calibration(camera: &LabCamera, base: &Path) -> Result<CameraModel, String> {
    let Some(file) = &camera.intrinsics else {
        return Err(format!(
            "a real camera needs its calibration: give `{}` an `intrinsics: \"calib/{}.toml\"` in the lab (`labflow calibrate camera` writes it)",
            camera.name, camera.name
        ));
    };
    let path = base.join(file);
    if !path.exists() {
        return Err(format!("its calibration {} does not exist yet: `labflow calibrate camera` writes it", path.display()));
    }
    let model = CameraModel::load(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    if let Some((w, h)) = camera.resolution {
        if (w, h) != (model.width, model.height) {
            return Err(format!(
                "the lab gives it {w} × {h}, and its calibration {} is for {} × {}",
                path.display(),
                model.width,
                model.height
            ));
        }
    }
    Ok(model)
}

pub(crate) async fn open(camera: &LabCamera, source: &CameraSource, base: &Path) -> Result<Opened, String> {
    let model = calibration(camera, base)?;
    let opened = crate::vision_worker::open_camera(source, model).await?;
    Ok(Opened {
        name: camera.name.clone(),
        driver: source.driver(),
        address: source.address(),
        state: opened.state,
        camera: opened.camera,
        vision: opened.vision,
    })
}
