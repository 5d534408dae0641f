//! Browser time and callbacks: waiting in async code, and the types of the JS callbacks
//! that the live view and the replay keep alive.

use std::time::Duration;

/// Resolves after `d`, through the browser's `setTimeout`.
pub async fn sleep(d: Duration) {
    let ms = i32::try_from(d.as_millis()).unwrap_or(i32::MAX);
    let promise = js_sys::Promise::new(&mut |resolve, _reject| {
        let _ = leptos::prelude::window()
            .set_timeout_with_callback_and_timeout_and_arguments_0(&resolve, ms);
    });
    let _ = wasm_bindgen_futures::JsFuture::from(promise).await;
}

/// A JS callback kept alive by its owner; taking it out of the slot drops it.
pub type Slot<T> = std::cell::RefCell<Option<T>>;
/// A `requestAnimationFrame` callback (its argument: the frame's timestamp in ms).
pub type FrameCallback = wasm_bindgen::closure::Closure<dyn FnMut(f64)>;
/// A callback without arguments (`onopen`, `onclose`).
pub type EventCallback = wasm_bindgen::closure::Closure<dyn FnMut()>;
/// A WebSocket `onmessage` callback.
pub type MessageCallback = wasm_bindgen::closure::Closure<dyn FnMut(web_sys::MessageEvent)>;
