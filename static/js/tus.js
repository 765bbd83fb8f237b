// tus-js-client as an ES module: its browser bundle, run as a module, sets window.tus.
import '/app/vendor/tus-js-client/tus.min.js';

export const { Upload, defaultOptions, isSupported } = window.tus;
export default window.tus;
