//! What the criterion benches share.

use texsim_pipeline::{PrimitiveIn, QuadIn, SceneError, Sink};

/// Every item of a trace, in order.
#[derive(Default)]
pub struct Collect {
    pub prims: Vec<PrimitiveIn>,
    pub quads: Vec<QuadIn>,
}

impl Sink for Collect {
    fn primitive(&mut self, p: &PrimitiveIn) -> Result<(), SceneError> {
        self.prims.push(*p);
        Ok(())
    }
    fn quad(&mut self, q: &QuadIn) -> Result<(), SceneError> {
        self.quads.push(*q);
        Ok(())
    }
}
